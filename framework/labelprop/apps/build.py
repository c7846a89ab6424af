"""Build datasets, stages and pipelines from a composed config (shared by every app)."""

from __future__ import annotations

import logging
from typing import Any, Dict, Optional, Tuple

from omegaconf import DictConfig

from labelprop.errors import ConfigError
from labelprop.pipeline import STAGES_USED, Pipeline
from labelprop.registry import build
from labelprop.stages import BASES, RunContext

log = logging.getLogger(__name__)


def build_dataset(cfg: DictConfig) -> Any:
    """The dataset reader; it reads its labels in the segmenter checkpoint's label set when
    :func:`checkpoint_label_set` says so."""
    adopted = checkpoint_label_set(cfg)
    return build(cfg.dataset) if adopted is None else build(cfg.dataset, label_set=adopted)


def checkpoint_label_set(cfg: DictConfig) -> Optional[str]:
    """The label set of ``segmenter.checkpoint`` when the dataset should read its labels in it, else None.

    A checkpoint carries the label set it was trained in. When that set differs from
    ``dataset.label_set`` but maps the same raw ids (e.g. a model trained in ``pandaset-sk-ps``, the
    8 SK∩PS classes, run on a PandaSet reader configured with ``pandaset``), the run uses the
    checkpoint's set, so the shipped name alone selects the classes. Any other mismatch is left to
    the checkpoint loader, which refuses it; ``evaluation.label_set`` turns this off.
    """
    from labelprop.labelsets import load_label_set

    seg, dataset = cfg.get("segmenter"), cfg.get("dataset")
    if seg is None or dataset is None or not seg.get("checkpoint") or not dataset.get("label_set"):
        return None
    if (cfg.get("evaluation") or {}).get("label_set"):
        return None
    from labelprop.backbone import NetworkSegmenter
    from labelprop.checkpoints import read_checkpoint

    segmenter = build(seg)
    if not isinstance(segmenter, NetworkSegmenter):
        return None
    ckpt = read_checkpoint(segmenter.resolve_checkpoint(str(seg.checkpoint)))
    name, configured = ckpt.get("labelprop", ckpt).get("label_set"), str(dataset.label_set)
    if not name or name == configured:
        return None
    try:
        theirs, ours = load_label_set(str(name)), load_label_set(configured)
    except ValueError:
        return None
    if theirs.is_cross_dataset or theirs.raw_ids != ours.raw_ids:
        return None
    log.info("segmenter.checkpoint=%s was trained in label set %s: the dataset's labels are read in it "
             "(dataset.label_set=%s maps the same raw ids)", seg.checkpoint, name, configured)
    return str(name)


def build_evaluation(cfg: DictConfig, dataset: Any) -> Tuple[Any, Optional[Any]]:
    """The label set the pipeline runs in, and the cross-dataset set that scores it (or None).

    Without ``evaluation.label_set`` the pipeline runs in the dataset's own label set and is
    scored in it. With ``evaluation.label_set=<pair>`` (e.g. ``sk-ps``) the pipeline runs in the
    pair's source classes, those of the model, and :class:`labelprop.runner.RunStats` scores it
    in the pair's common classes.
    """
    from labelprop.labelsets import available_label_sets, load_label_set

    name = (cfg.get("evaluation") or {}).get("label_set")
    if not name:
        return dataset.label_set, None
    try:
        pair = load_label_set(str(name))
    except ValueError as err:
        raise ConfigError(f"evaluation.label_set: {err}") from None
    own = dataset.label_set.name
    if not pair.is_cross_dataset:
        raise ConfigError(f"evaluation.label_set={name} is a native label set; name a cross-dataset set "
                          f"<source>-<target> whose target is {own}")
    if pair.target != own:
        sets = [n for n in available_label_sets() if load_label_set(n).target == own]
        raise ConfigError(f"evaluation.label_set={name} scores {pair.target} ground truth but the dataset reads "
                          f"{own} labels; choose a set whose target is {own}: {', '.join(sets) or 'none ships'}")
    return load_label_set(pair.source), pair


def build_stages(cfg: DictConfig, mode: str) -> Dict[str, Any]:
    """Instantiate the stages ``mode`` uses; each must subclass its stage base."""
    stages: Dict[str, Any] = {}
    for kind in STAGES_USED[mode]:
        node = cfg.get(kind)
        if node is None:
            raise ConfigError(f"pipeline={mode} needs a {kind}; choose one with {kind}=NAME (see labelprop-plugins)")
        stage = build(node)
        if not isinstance(stage, BASES[kind]):
            raise ConfigError(f"{kind}: {type(stage).__name__} is not a labelprop.stages.{BASES[kind].__name__}")
        stages[kind] = stage
    return stages


def build_pipeline(cfg: DictConfig, label_set: Any) -> Pipeline:
    mode = cfg.pipeline.mode
    if mode not in STAGES_USED:
        raise ConfigError(f"pipeline.mode={mode!r}: choose one of {', '.join(STAGES_USED)}")
    context = RunContext(label_set=label_set, seed=int(cfg.seed))
    return Pipeline(mode, build_stages(cfg, mode), context, overlap=bool(cfg.pipeline.get("overlap", True)))
