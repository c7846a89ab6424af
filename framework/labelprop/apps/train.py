"""``labelprop-train``: train a backbone on the samples of a pipeline mode (see docs/training.md).

Examples::

    labelprop-train dataset.root=/data/kitti segmenter=kpconv_small pipeline=labelprop
    labelprop-train ... trainer.devices=2 trainer.strategy=ddp
    labelprop-train ... hydra.run.dir=runs/train/<that run> resume=true
"""

from __future__ import annotations

from typing import Any, Dict, Optional

from labelprop.apps.common import run_app, run_dir
from labelprop.apps.preflight import AppSpec


def task(cfg: Any, registry: Any) -> Optional[Dict[str, Any]]:
    from labelprop.training.run import train

    return train(cfg, registry, out_dir=run_dir())


def main() -> None:
    run_app("train", task, AppSpec("train", outputs=("config.yaml", "metrics.json", "checkpoints", "segmenter_best.pt", "logs"), resumable=True))


if __name__ == "__main__":  # pragma: no cover
    main()
