"""``labelprop-infer``: run a pipeline over a dataset; write predictions, poses and metrics.json."""

from __future__ import annotations

import logging
from typing import Any, Dict

from omegaconf import DictConfig

from labelprop.apps.build import build_dataset, build_evaluation, build_pipeline
from labelprop.apps.common import run_app, run_dir
from labelprop.apps.preflight import AppSpec
from labelprop.io.atomic import write_json
from labelprop.metrics import format_table
from labelprop.registry import Registry
from labelprop.runner import OutputOptions, run_sequences

log = logging.getLogger("labelprop.infer")


def infer(cfg: DictConfig, registry: Registry) -> Dict[str, Any]:
    out = run_dir()
    dataset = build_dataset(cfg)
    predicts_in, evaluation = build_evaluation(cfg, dataset)
    pipeline = build_pipeline(cfg, predicts_in)
    metrics = run_sequences(
        dataset, pipeline, OutputOptions(root=out, labels=cfg.output.labels, poses=cfg.output.poses),
        progress=cfg.progress, evaluation=evaluation,
    )
    metrics["pipeline"] = pipeline.mode
    metrics["sequences"] = dataset.sequences()
    write_json(out / "metrics.json", metrics)
    rows = [{"class": k, "IoU": "-" if v is None else f"{v:.1f}"} for k, v in metrics["iou"].items()]
    log.info("per-class IoU (%%):\n%s", format_table(rows, ["class", "IoU"]))
    log.info(
        "%s: mIoU %s over %d labelled frame(s) (%d unlabelled skipped), %.2f Hz; wrote %s",
        pipeline.mode, metrics["miou"], metrics["frames_labelled"], metrics["frames_unlabelled"],
        metrics["hz"] or 0.0, out / "metrics.json",
    )
    return metrics


def main() -> None:
    run_app("infer", infer, AppSpec("infer", outputs=("config.yaml", "metrics.json", "sequences")))


if __name__ == "__main__":
    main()
