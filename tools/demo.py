"""`make demo`: simulate an unseen drive with two sensors, segment it with 3DLabelProp and the
single-scan baseline using the shipped demo models, print a table and write pictures.

Everything runs offline on CPU from shipped code and checkpoints:

1. `labelprop-simulate` (through its Python API) renders the same drive (scene
   seed never used in training) with `hdl64`, the training sensor, and
   `hdl32`, a sensor the models never saw (32 beams instead of 64).
2. For each sensor and each backbone (`kpconv_small`, `srunet_small`), `pipeline=labelprop`
   with the cluster-trained demo model and `pipeline=single_scan` with the scan-trained one.
3. A table (mIoU per sensor per method, Hz) on stdout and in demo-out/results.md;
   bird's-eye views coloured by predicted class and by correct/wrong (blue/red,
   as the paper's qualitative figure); coloured PLY files for any viewer.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Dict, List

import numpy as np

from labelprop.allocator import keep_freed_memory
from labelprop.api import infer
from labelprop.labelsets import load_label_set
from labelprop.metrics import format_table
from labelprop.registry import Registry

log = logging.getLogger("labelprop.demo")

DEMO_SCENE_SEED = 90210  # never used to make training data (docs/results.md lists the training seeds)
SENSORS = ["hdl64", "hdl32"]  # hdl32: unseen; the sensor-shift table shows the widest single-scan drop there
METHODS = {
    # method -> (pipeline, segmenter, checkpoint name shipped with the plugin); docs/results.md says how each was made
    "3DLabelProp (KPConv)": ("labelprop", "kpconv_small", "demo"),
    "single-scan (KPConv)": ("single_scan", "kpconv_small", "demo_single_scan"),
    "3DLabelProp (SRU-Net)": ("labelprop", "srunet_small", "demo"),  # the whole frame in about a second
    "single-scan (SRU-Net)": ("single_scan", "srunet_small", "demo_single_scan"),
}
CORRECT, WRONG, UNLABELLED = (40, 90, 230), (230, 40, 40), (160, 160, 160)
BACKGROUND = (255, 255, 255)  # white: the unlabelled grey and the "no prediction" black stay visible


def simulate(root: Path, sensor: str, frames: int) -> Path:
    from labelprop.simulator import simulate_sequence

    if (root / "sequences" / "00" / "velodyne").is_dir() and len(
        list((root / "sequences" / "00" / "velodyne").glob("*.bin"))
    ) == frames:
        return root
    simulate_sequence(root, sensor=sensor, scene_seed=DEMO_SCENE_SEED, frames=frames, progress=False)
    return root


EXTENT = {"solid_state": (-5.0, 55.0, -30.0, 30.0),  # front-facing: look ahead; others: 40 m around
          "pandar_gt": (-35.0, 15.0, 0.0, 60.0)}  # PandaSet's PandarGT looks along +y of the pose frame
DEFAULT_EXTENT = (-40.0, 40.0, -40.0, 40.0)


ERROR_LEGEND = [("correct", CORRECT), ("wrong", WRONG), ("unlabelled", UNLABELLED)]


def class_legend(label_set, labels: np.ndarray) -> List[tuple]:
    """Legend entries of the classes present in ``labels`` (and "no prediction" for -1)."""
    present = np.unique(labels)
    entries = [(label_set.classes[i], tuple(label_set.colors[i])) for i in present if i >= 0]
    return entries + ([("no prediction", (0, 0, 0))] if (present < 0).any() else [])


def pictures(out: Path, name: str, frame, label_set, sensor: str, method: str) -> Dict[str, object]:
    """BEV by class and by correctness (titled, in metres, with legends), plus coloured PLY, for one FrameResult."""
    from labelprop.report.bev import bev_figure
    from labelprop.viz import bev_image, colorize, write_ply

    scan = frame.scan
    pred = frame.fused.labels
    by_class = colorize(pred, label_set.colors)  # -1 (no prediction) -> black
    gt = scan.labels if scan.labels is not None else np.full(len(scan), -1)
    right = np.where(gt < 0, 0, np.where(pred == gt, 1, 2))
    by_error = np.array([UNLABELLED, CORRECT, WRONG], np.uint8)[right]
    extent = EXTENT.get(sensor, DEFAULT_EXTENT)
    files: Dict[str, object] = {}
    for tag, colors, legend, what in (("classes", by_class, class_legend(label_set, pred), "predicted class"),
                                      ("errors", by_error, ERROR_LEGEND, "correct / wrong")):
        img = bev_image(scan.points, colors, extent=extent, resolution=0.1, background=BACKGROUND)
        title = f"{method} on {sensor}, frame {scan.frame}: {what}"
        files[tag] = str(bev_figure(out / f"{name}_{tag}", [(method, img)], extent, legend, title)[0])
        files[tag + "_image"] = img
    ply = out / f"{name}_classes.ply"
    write_ply(ply, scan.points, by_class)
    files["ply"] = str(ply)
    return files


def main(argv: List[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="demo-out", help="output folder (default demo-out)")
    parser.add_argument("--frames", type=int, default=8, help="frames per sensor (default 8)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    keep_freed_memory()  # as the apps do: frames reuse their large temporaries (docs/decisions.md)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    registry = Registry.discover()
    label_set = load_label_set("semantickitti")
    rows = []
    panels: Dict[str, list] = {}
    t_start = time.perf_counter()
    for sensor in SENSORS:
        data = simulate(out / "data" / sensor, sensor, args.frames)
        for method, (mode, segmenter, checkpoint) in METHODS.items():
            kept = {}

            def keep_last(result, kept=kept):
                kept["frame"] = result

            name = f"{sensor}_{mode}_{segmenter}"
            overrides = [
                f"dataset.root={data}", f"pipeline={mode}", f"segmenter={segmenter}",
                f"segmenter.checkpoint={checkpoint}", "segmenter.device=cpu", "odometry=poses", "progress=true",
            ]
            log.info("running %s on %s (%s)", method, sensor, " ".join(overrides))
            metrics = infer(overrides, out_dir=out / "runs" / name, on_frame=keep_last, registry=registry)
            files = pictures(out / "pictures", name, kept["frame"], label_set, sensor, method)
            miou = "-" if metrics["miou"] is None else f"{metrics['miou']:.1f}"
            panels.setdefault(sensor, []).append((f"{method}: mIoU {miou} over {metrics['frames']} frames",
                                                  files["errors_image"]))
            rows.append({
                "sensor": sensor + (" (source)" if sensor == "hdl64" else " (unseen)"),
                "method": method,
                "mIoU": f"{metrics['miou']:.1f}" if metrics["miou"] is not None else "-",
                "Hz": f"{metrics['hz']:.2f}",
                "propagated": "-" if mode != "labelprop" else f"{100 * metrics['propagation']['coverage']:.0f}%",
                "pictures": files["classes"],
            })
    from labelprop.report.bev import bev_figure

    for sensor, images in panels.items():  # one picture per sensor: the methods side by side, correct/wrong
        seen = "training sensor" if sensor == "hdl64" else "unseen sensor"
        bev_figure(out / "pictures" / f"{sensor}_methods_errors", images, EXTENT.get(sensor, DEFAULT_EXTENT),
                   ERROR_LEGEND, f"Last frame on {sensor} ({seen}): correct and wrong points per method")
    table = format_table(rows, ["sensor", "method", "mIoU", "Hz", "propagated", "pictures"])
    sys.stdout.write("\n" + table + "\n")
    (out / "results.md").write_text("```\n" + table + "\n```\n")
    (out / "results.json").write_text(json.dumps(rows, indent=2))
    log.info("demo done in %.0f s; pictures in %s (<sensor>_methods_errors.png: %s left to right, blue "
             "correct, red wrong), PLY files beside them", time.perf_counter() - t_start, out / "pictures",
             ", ".join(METHODS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
