"""Python entry points mirroring the command-line apps (for notebooks, tools and tests).

    from labelprop.api import compose, infer
    cfg = compose("infer", ["dataset.root=/data/sk", "pipeline=single_scan"])
    metrics = infer(["dataset.root=/data/sk", "segmenter=ground_truth"], out_dir="runs/mine")

The same config tree, the same plugin discovery and the same validation as the
console scripts.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Dict, Optional, Sequence

from omegaconf import DictConfig

from labelprop.io import atomic
from labelprop.registry import Registry


def compose(config_name: str, overrides: Sequence[str] = (), registry: Optional[Registry] = None,
            return_hydra_config: bool = False) -> DictConfig:
    """Compose ``conf/<config_name>.yaml`` with ``overrides`` after discovering plugins."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from labelprop.apps.common import check_stage_choices, store_configs
    from labelprop.apps.preflight import CONFIG_PACKAGE

    registry = registry or Registry.discover()
    store_configs(registry)
    check_stage_choices(list(overrides), registry)
    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    with initialize_config_module(config_module=CONFIG_PACKAGE, version_base="1.3"):
        return hydra_compose(config_name=config_name, overrides=list(overrides),
                             return_hydra_config=return_hydra_config)


def infer(
    overrides: Sequence[str],
    out_dir: Optional[Path] = None,
    on_frame: Optional[Callable[[Any], None]] = None,
    registry: Optional[Registry] = None,
) -> Dict[str, Any]:
    """Run ``labelprop-infer`` in-process; writes predictions/metrics.json under ``out_dir`` when given."""
    from omegaconf import OmegaConf

    from labelprop.apps.build import build_dataset, build_evaluation, build_pipeline
    from labelprop.io.atomic import write_json
    from labelprop.runner import OutputOptions, run_sequences

    cfg = compose("infer", overrides, registry)
    dataset = build_dataset(cfg)
    predicts_in, evaluation = build_evaluation(cfg, dataset)
    pipeline = build_pipeline(cfg, predicts_in)
    root = Path(out_dir) if out_dir is not None else None
    output = OutputOptions(root=root, labels=bool(cfg.output.labels), poses=bool(cfg.output.poses))
    metrics = run_sequences(dataset, pipeline, output, progress=bool(cfg.progress), on_frame=on_frame,
                            evaluation=evaluation)
    metrics["pipeline"] = pipeline.mode
    if root is not None:
        root.mkdir(parents=True, exist_ok=True)
        atomic.write_text(root / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
        write_json(root / "metrics.json", metrics)
    return metrics
