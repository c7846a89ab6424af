"""The paper's sensor-shift experiment on simulated data, as a generated table.

For each simulated sensor, the same unseen drive (scene seed never used in
training) is segmented by 3DLabelProp, the single-scan baseline and the
pseudo-dense baseline, with models trained on `hdl64` only. The table goes to
stdout, to `<out>/sensor_shift.json`, and with `--write-docs` between the
markers in docs/results.md.

    python tools/sensor_shift.py --frames 20 --write-docs
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Dict, List

from labelprop.api import infer
from labelprop.registry import Registry

log = logging.getLogger("labelprop.sensor_shift")

ROOT = Path(__file__).resolve().parents[1]
RESULTS_MD = ROOT / "docs" / "results.md"
CHART = ROOT / "docs" / "images" / "sensor_shift.png"
COLORS = [(40, 90, 230), (230, 120, 40), (60, 170, 90), (150, 150, 150), (170, 60, 170), (40, 170, 190)]
BEGIN, END = "<!-- sensor-shift:begin -->", "<!-- sensor-shift:end -->"
SCENE_SEED = 90210
SENSORS = ["hdl64", "sk32", "hdl32", "pandar64", "solid_state"]
# method -> (pipeline, segmenter, checkpoint)
METHODS = {
    "3DLabelProp (KPConv)": ("labelprop", "kpconv_small", "demo"),
    "single-scan (KPConv)": ("single_scan", "kpconv_small", "demo_single_scan"),
    "pseudo-dense (KPConv)": ("pseudo_dense", "kpconv_small", "demo_pseudo_dense"),
    # the cluster-trained model on whole pseudo-dense clouds (densified clusters are pseudo-dense too)
    "pseudo-dense (KPConv, cluster model)": ("pseudo_dense", "kpconv_small", "demo"),
    "single-scan (SRU-Net)": ("single_scan", "srunet_small", "demo_single_scan"),
}


def run(out: Path, frames: int, sensors: List[str], methods: List[str]) -> List[Dict[str, object]]:
    from labelprop.simulator import simulate_sequence

    registry = Registry.discover()
    rows = []
    for sensor in sensors:
        data = out / "data" / sensor
        if not (data / "sequences/00/velodyne").is_dir():
            simulate_sequence(data, sensor=sensor, scene_seed=SCENE_SEED, frames=frames, progress=False)
        for method in methods:
            mode, segmenter, ckpt = METHODS[method]
            metrics = infer(
                [f"dataset.root={data}", f"dataset.num_frames={frames}", f"pipeline={mode}",
                 f"segmenter={segmenter}", f"segmenter.checkpoint={ckpt}", "segmenter.device=cpu",
                 "progress=false", "output.labels=false"],
                out_dir=out / "runs" / f"{sensor}_{mode}_{segmenter}_{ckpt}", registry=registry,
            )
            rows.append({"sensor": sensor, "method": method, "miou": metrics["miou"], "hz": metrics["hz"],
                         "iou": metrics["iou"], "frames": metrics["frames"]})
            log.info("%s %s: mIoU %s", sensor, method, metrics["miou"])
    return rows


def table(rows: List[Dict[str, object]], sensors: List[str], methods: List[str]) -> str:
    by = {(r["sensor"], r["method"]): r for r in rows}
    header = "| method | " + " | ".join(f"{s}{' (source)' if s == 'hdl64' else ''}" for s in sensors) + " | Hz (hdl64) |"
    lines = [header, "|" + "---|" * (len(sensors) + 2)]
    for m in methods:
        cells = []
        for s in sensors:
            r = by.get((s, m))
            cells.append("-" if r is None or r["miou"] is None else f"{r['miou']:.1f}")
        hz = by.get(("hdl64", m))
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {hz['hz']:.2f} |" if hz else f"| {m} | " + " | ".join(cells) + " | - |")
    return "\n".join(lines)


def chart(rows: List[Dict[str, object]], sensors: List[str], methods: List[str]) -> "np.ndarray":
    """The table as a grouped bar chart (one group per sensor, one bar per method)."""
    import numpy as np

    from labelprop.viz import bar_chart

    by = {(r["sensor"], r["method"]): r["miou"] for r in rows}
    values = np.array([[np.nan if by.get((s, m)) is None else float(by[(s, m)]) for s in sensors] for m in methods])
    names = [s + " (source)" if s == "hdl64" else s for s in sensors]
    colors = np.array([COLORS[i % len(COLORS)] for i in range(len(methods))], np.uint8)
    return bar_chart(names, methods, values, colors, title="mIoU per sensor, all models trained on hdl64",
                     y_label="mIoU %")


def main(argv: List[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="runs/sensor-shift")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--sensors", nargs="+", default=SENSORS)
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--write-docs", action="store_true", help="replace the table in docs/results.md")
    parser.add_argument("--from-json", action="store_true",
                        help="re-render <out>/sensor_shift.json instead of running again")
    parser.add_argument("--merge", action="store_true",
                        help="keep the other methods' rows of <out>/sensor_shift.json (rerun some methods only)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    out = Path(args.out)
    saved = out / "sensor_shift.json"
    methods = args.methods
    if args.from_json:
        rows = json.loads(saved.read_text())
        methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    else:
        rows = run(out, args.frames, args.sensors, args.methods)
        if args.merge and saved.exists():
            kept = [r for r in json.loads(saved.read_text()) if r["method"] not in args.methods]
            rows = kept + rows
            methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
        saved.write_text(json.dumps(rows, indent=2))
    text = table(rows, args.sensors, methods)
    sys.stdout.write(text + "\n")
    from labelprop.viz import write_png

    picture = chart(rows, args.sensors, methods)
    write_png(out / "sensor_shift.png", picture)
    log.info("chart: %s", out / "sensor_shift.png")
    if args.write_docs:
        write_png(CHART, picture)
        doc = RESULTS_MD.read_text()
        if BEGIN not in doc or END not in doc:
            raise SystemExit(f"{RESULTS_MD} has no {BEGIN} ... {END} markers")
        head, rest = doc.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        # the command that remakes the whole table in one run (merged or re-rendered tables included)
        frames = max((int(r["frames"]) for r in rows), default=args.frames)
        cmd = f"python tools/sensor_shift.py --frames {frames}"
        if args.sensors != SENSORS:
            cmd += " --sensors " + " ".join(args.sensors)
        if methods != list(METHODS):
            cmd += " --methods " + " ".join(f"'{m}'" for m in methods)
        RESULTS_MD.write_text(f"{head}{BEGIN}\n{text}\n\n![mIoU per sensor and method](images/sensor_shift.png)\n\n"
                              f"Generated by `{cmd}`.\n{END}{tail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
