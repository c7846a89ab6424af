"""The real-data sensor shift (issue 23): P64-trained models on the validation frames of both PandaSet sensors.

    python tools/pandaset_experiment.py --root ../shared/data/real/pandaset-002-40f --out runs/pandaset-eval
    python tools/pandaset_experiment.py --sensors pandar_gt --methods single-scan ...   # one run; --report-only tabulates

Runs 3DLabelProp, single-scan and pseudo-dense, each with its ``kpconv_small`` checkpoint
(``pandaset_p64``, ``pandaset_p64_single_scan``, ``pandaset_p64_pseudo_dense``: shipped names, or
``<name>.pt`` files in ``--weights DIR``), on frames 30-39 of
sequence 002 with ``dataset.sensor=pandar64`` (P64, the training sensor) and ``pandar_gt`` (PFF, never
seen), in the label set the models were trained in (``pandaset-sk-ps``: the 8 SK∩PS classes).
Writes ``<out>/<sensor>_<mode>/metrics.json``, ``<out>/results.json`` (every run's mIoU, accuracy,
per-class IoU, Hz and propagated share, and the constant answer's), the markdown tables of
docs/results.md (``<out>/results.md``) and ``<out>/pictures/pandaset_<sensor>_methods_errors.png`` per sensor:
the last frame's bird's-eye view, blue correct, red wrong, grey unlabelled, the methods left to right.

The constant answer is the floor a model must beat: every point labelled with the most frequent class
of the sensor's validation frames (the best any single class can score there).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Dict, List

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from demo import DEFAULT_EXTENT, ERROR_LEGEND, EXTENT, pictures  # noqa: E402  (the demo's pictures, same colours)

from labelprop.api import infer  # noqa: E402
from labelprop.labelsets import load_label_set  # noqa: E402
from labelprop.registry import Registry  # noqa: E402

log = logging.getLogger("pandaset_experiment")

LABEL_SET = "pandaset-sk-ps"  # what the P64 models are trained and scored in
METHODS = {  # name -> (pipeline mode, checkpoint)
    "3DLabelProp": ("labelprop", "pandaset_p64"),
    "single-scan": ("single_scan", "pandaset_p64_single_scan"),
    "pseudo-dense": ("pseudo_dense", "pandaset_p64_pseudo_dense"),
}
SENSORS = {"pandar64": "P64", "pandar_gt": "PFF"}
# The paper's KPConv-backbone rows, trained on SemanticKITTI, scored in SK∩PS (its Tables "accumulation" and
# "DG from SK"): (P64, PFF) mIoU.
PAPER = {"3DLabelProp": (57.3, 59.3), "single-scan": (32.7, 21.1), "pseudo-dense": (47.8, 45.0)}


def fmt(value: object, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def constant_answer(root: str, sensor: str, first_frame: int, frames: int, label_set) -> Dict[str, object]:
    """mIoU and accuracy (%) of labelling every point with the validation frames' most frequent class.

    Predicting class ``k`` everywhere gives ``IoU_k = n_k / N`` and 0 for the other classes present
    (in the ground truth or predicted), so the majority class is the best constant answer.
    """
    from labelprop.datasets.pandaset import PandaSetDataset

    dataset = PandaSetDataset(root=root, sequences=["002"], sensor=sensor, label_set=label_set.name,
                              first_frame=first_frame, num_frames=frames)
    counts = np.zeros(label_set.num_classes, np.int64)
    for frame in dataset.frame_ids("002"):
        labels = dataset.read("002", frame).labels
        counts += np.bincount(labels[labels >= 0], minlength=label_set.num_classes)
    k = int(counts.argmax())
    share = counts[k] / counts.sum()
    return {"class": label_set.classes[k], "miou": 100 * share / int((counts > 0).sum()), "accuracy": 100 * share}


def tables(results: Dict[str, Dict[str, dict]], label_set, constant: Dict[str, dict]) -> str:
    lines = ["| method | P64 mIoU | PFF mIoU | retention PFF/P64 | paper P64 | paper PFF | paper retention "
             "| Hz P64 | Hz PFF | propagated P64 | propagated PFF |", "|" + "---|" * 11]
    for method in METHODS:
        m64, mgt = results[method]["pandar64"], results[method]["pandar_gt"]
        ret = None if not m64["miou"] else 100 * mgt["miou"] / m64["miou"]
        p64, pff = PAPER[method]
        prop = [fmt(100 * r["propagation"]["coverage"], 0) + " %" if method == "3DLabelProp" else "-"
                for r in (m64, mgt)]
        lines.append(f"| {method} (KPConv) | {fmt(m64['miou'])} | {fmt(mgt['miou'])} | {fmt(ret, 0)} % | {p64} | "
                     f"{pff} | {100 * pff / p64:.0f} % | {fmt(m64['hz'], 2)} | {fmt(mgt['hz'], 2)} | "
                     f"{prop[0]} | {prop[1]} |")
    c64, cgt = constant["pandar64"], constant["pandar_gt"]
    lines.append(f"| constant answer ({c64['class']} / {cgt['class']}) | {fmt(c64['miou'])} | {fmt(cgt['miou'])} | "
                 "- | - | - | - | - | - | - | - |")
    acc = ["| accuracy (%) | P64 | PFF |", "|---|---|---|"]
    acc += [f"| {m} | {fmt(results[m]['pandar64']['accuracy'])} | {fmt(results[m]['pandar_gt']['accuracy'])} |"
            for m in METHODS]
    acc.append(f"| constant answer | {fmt(c64['accuracy'])} | {fmt(cgt['accuracy'])} |")
    present = [c for c in label_set.classes
               if any(results[m][s]["iou"].get(c) is not None for m in METHODS for s in SENSORS)]
    head = "| class | " + " | ".join(f"{m} {SENSORS[s]}" for m in METHODS for s in SENSORS) + " |"
    rows = [head, "|" + "---|" * (1 + len(METHODS) * len(SENSORS))]
    for c in present:
        rows.append(f"| {c} | " + " | ".join(fmt(results[m][s]["iou"].get(c)) for m in METHODS for s in SENSORS)
                    + " |")
    return ("\n".join(lines) + "\n\n" + "\n".join(acc) + "\n\nPer-class IoU (%):\n\n" + "\n".join(rows)
            + "\n")


def run(args: argparse.Namespace, out: Path, label_set) -> None:
    """Infer every selected (sensor, method): metrics.json and the last frame's pictures per run."""
    from labelprop.viz import write_png

    registry = Registry.discover()
    for sensor in args.sensors:
        for method in args.methods:
            mode, checkpoint = METHODS[method]
            if args.weights:
                checkpoint = str((Path(args.weights) / f"{checkpoint}.pt").resolve())
            kept: dict = {}
            overrides = ["dataset=pandaset", f"dataset.root={Path(args.root).resolve()}", 'dataset.sequences=["002"]',
                         f"dataset.sensor={sensor}", f"dataset.label_set={LABEL_SET}",
                         f"dataset.first_frame={args.first_frame}",
                         f"dataset.num_frames={args.frames}", f"pipeline={mode}", "segmenter=kpconv_small",
                         f"segmenter.checkpoint={checkpoint}", "segmenter.device=cpu", "odometry=poses",
                         "progress=false"]
            log.info("%s on %s: labelprop-infer %s", method, sensor, " ".join(overrides))
            metrics = infer(overrides, out_dir=out / f"{sensor}_{mode}",
                            on_frame=lambda r, kept=kept: kept.__setitem__("frame", r), registry=registry)
            files = pictures(out / "pictures", f"{sensor}_{mode}", kept["frame"], label_set, sensor, method)
            write_png(out / "pictures" / f"{sensor}_{mode}_errors_raster.png", files["errors_image"])
            log.info("%s on %s: mIoU %s, %s Hz", method, sensor, fmt(metrics["miou"]), fmt(metrics["hz"], 2))


def report(args: argparse.Namespace, out: Path, label_set) -> str:
    """The tables, results.json and the side-by-side error picture from every run's outputs."""
    from labelprop.report.bev import bev_figure
    from labelprop.viz import read_png

    results = {m: {s: json.loads((out / f"{s}_{mode}" / "metrics.json").read_text()) for s in SENSORS}
               for m, (mode, _) in METHODS.items()}
    constant = {s: constant_answer(args.root, s, args.first_frame, args.frames, label_set) for s in SENSORS}
    keys = ("miou", "accuracy", "iou", "hz")
    summary = {"label_set": label_set.name, "frames": [args.first_frame, args.first_frame + args.frames - 1],
               "constant_answer": constant,
               "runs": {m: {s: {k: r.get(k) for k in keys} | {"propagated": r["propagation"]["coverage"]}
                            for s, r in per.items()} for m, per in results.items()}}
    (out / "results.json").write_text(json.dumps(summary, indent=1))
    for sensor, short in SENSORS.items():  # per sensor: the methods side by side, correct / wrong
        panels = [(f"{m}: mIoU {fmt(results[m][sensor]['miou'])}",
                   read_png(out / "pictures" / f"{sensor}_{mode}_errors_raster.png")) for m, (mode, _) in METHODS.items()]
        seen = "the training sensor" if sensor == "pandar64" else "never seen in training"
        bev_figure(out / "pictures" / f"pandaset_{sensor}_methods_errors", panels, EXTENT.get(sensor, DEFAULT_EXTENT),
                   ERROR_LEGEND, f"PandaSet 002, frame {args.first_frame + args.frames - 1}, {short} ({seen}): "
                   "correct and wrong points")
    text = tables(results, label_set, constant)
    (out / "results.md").write_text(text)
    return text


def main(argv: List[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", default="../shared/data/real/pandaset-002-40f", help="PandaSet folder")
    parser.add_argument("--out", default="runs/pandaset-eval", help="output folder")
    parser.add_argument("--first-frame", type=int, default=30, help="first validation frame (default 30)")
    parser.add_argument("--frames", type=int, default=10, help="validation frames (default 10: 30-39)")
    parser.add_argument("--methods", nargs="*", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--sensors", nargs="*", default=list(SENSORS), choices=list(SENSORS))
    parser.add_argument("--weights", default=None, help="folder of <name>.pt checkpoints (default: shipped names)")
    parser.add_argument("--report-only", action="store_true", help="only tabulate the runs already in --out")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    out = Path(args.out)
    label_set = load_label_set(LABEL_SET)
    if not args.report_only:
        run(args, out, label_set)
    if args.report_only or (set(args.methods) == set(METHODS) and set(args.sensors) == set(SENSORS)):
        sys.stdout.write(report(args, out, label_set))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
