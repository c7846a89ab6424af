"""Reader throughput: scans per second of each registered dataset reader, file decode included.

Usage: python tools/bench_readers.py [--real ../shared/data/real] [--repeats 5] [--out readers.json]

Real files where the project has them (SemanticKITTI and SK32 on the six KITTI HDL-64E scans, nuScenes on
the whole 34,688-point scan behind tables written here, PandaSet on its 40 frames when that reader is
registered); full-size files written here to each format's schema otherwise (Waymo TOP 64 x 2,650 range
images with both returns, labels and per-pixel poses, SemanticPOSS 40 x 1,800 tags, ParisLuco3D HDL-32E-sized PLY scans).
Each reader reads every frame ``--repeats`` times after one warm-up pass (so the page cache holds the
files: the figure is decode cost, not disk speed); the fastest pass is the figure, the median pass is
given beside it.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import pickle
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

from labelprop.datasets.base import Dataset
from labelprop.datasets.ply import write_ply
from labelprop.io import semantickitti as skio
from labelprop.registry import Registry

log = logging.getLogger("bench_readers")
ROOT = Path(__file__).resolve().parents[1]


def _label_set(folder: Path, ids: range) -> str:
    """A one-class label set over ``ids`` (the timing does not depend on which set maps the ids)."""
    path = folder / "bench_labels.yaml"
    path.write_text("name: bench\nclasses: [a]\nlearning_map:\n" + "".join(f"  {i}: a\n" for i in ids))
    return str(path)


def _nuscenes(real: Path, tmp: Path) -> Optional[Dict[str, Any]]:
    full = real / "nuscenes-samples" / "full_scan_unlabelled"
    if not full.is_dir():
        return None
    from scipy.spatial.transform import Rotation

    info = pickle.loads((full / "n015-2018-07-24-11-22-45+0800.pkl").read_bytes())["data_list"][0]
    scan = "samples/LIDAR_TOP/" + info["lidar_points"]["lidar_path"]

    def quat(m):
        x, y, z, w = Rotation.from_matrix(np.asarray(m)[:3, :3]).as_quat()
        return [w, x, y, z]

    ego, cal = np.asarray(info["ego2global"]), np.asarray(info["lidar_points"]["lidar2ego"])
    frames = 10
    folder = tmp / "ns" / "v1.0-mini"
    folder.mkdir(parents=True)
    tables = {
        "scene": [{"token": "sc", "name": "scene-0061", "log_token": "l", "nbr_samples": frames}],
        "sample": [{"token": f"s{i}", "timestamp": i, "scene_token": "sc"} for i in range(frames)],
        "sample_data": [{"token": f"d{i}", "sample_token": f"s{i}", "ego_pose_token": "e", "calibrated_sensor_token": "c",
                         "filename": scan, "timestamp": i, "is_key_frame": True} for i in range(frames)],
        "ego_pose": [{"token": "e", "translation": ego[:3, 3].tolist(), "rotation": quat(ego)}],
        "calibrated_sensor": [{"token": "c", "sensor_token": "t", "translation": cal[:3, 3].tolist(), "rotation": quat(cal)}],
        "sensor": [{"token": "t", "channel": "LIDAR_TOP", "modality": "lidar"}],
    }
    for name, rows in tables.items():
        (folder / f"{name}.json").write_text(json.dumps(rows))
    return {"root": str(full), "tables": str(tmp / "ns"), "label_set": _label_set(tmp, range(32)),
            "source": "real scan (34,688 points), tables written here"}


def _waymo(tmp: Path, frames: int = 5) -> Dict[str, Any]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    rng = np.random.default_rng(0)
    h, w, seg = 64, 2650, "bench_segment"
    times = [1_000_000 + 100_000 * i for i in range(frames)]
    lidar_rows = {"key.segment_context_name": [seg] * frames, "key.frame_timestamp_micros": times,
                  "key.laser_name": [1] * frames}
    lidar: Dict[str, Any] = dict(lidar_rows)
    labels: Dict[str, Any] = dict(lidar_rows)
    for r in (1, 2):
        imgs = []
        for _ in range(frames):
            img = rng.uniform(0, 1, (h, w, 4)).astype(np.float32)
            img[..., 0] = np.where(rng.random((h, w)) < 0.9, rng.uniform(1, 75, (h, w)), -1)
            imgs.append(img.reshape(-1))
        lidar[f"[LiDARComponent].range_image_return{r}.values"] = pa.array(imgs, pa.list_(pa.float32()))
        lidar[f"[LiDARComponent].range_image_return{r}.shape"] = [[h, w, 4]] * frames
        labels[f"[LiDARSegmentationLabelComponent].range_image_return{r}.values"] = pa.array(
            [rng.integers(0, 23, h * w * 2).astype(np.int32) for _ in range(frames)], pa.list_(pa.int32()))
        labels[f"[LiDARSegmentationLabelComponent].range_image_return{r}.shape"] = [[h, w, 2]] * frames
    calib = {"key.segment_context_name": [seg], "key.laser_name": [1],
             "[LiDARCalibrationComponent].extrinsic.transform": [np.eye(4).reshape(-1).tolist()],
             "[LiDARCalibrationComponent].beam_inclination.min": [-0.31],
             "[LiDARCalibrationComponent].beam_inclination.max": [0.04],
             "[LiDARCalibrationComponent].beam_inclination.values": [np.linspace(-0.31, 0.04, h).tolist()]}
    pose = {"key.segment_context_name": [seg] * frames, "key.frame_timestamp_micros": times,
            "[VehiclePoseComponent].world_from_vehicle.transform": [np.eye(4).reshape(-1).tolist()] * frames}
    pixel_pose = dict(lidar_rows, **{
        "[LiDARPoseComponent].range_image_return1.values": pa.array(
            [rng.normal(0, 0.01, h * w * 6).astype(np.float32) for _ in range(frames)], pa.list_(pa.float32())),
        "[LiDARPoseComponent].range_image_return1.shape": [[h, w, 6]] * frames})
    for component, cols in (("lidar", lidar), ("lidar_segmentation", labels), ("lidar_calibration", calib),
                            ("vehicle_pose", pose), ("lidar_pose", pixel_pose)):
        (tmp / "waymo" / component).mkdir(parents=True)
        table = pa.table(cols)
        if "key.laser_name" in cols:
            table = table.set_column(table.schema.get_field_index("key.laser_name"), "key.laser_name",
                                     pa.array(cols["key.laser_name"], pa.int8()))
        pq.write_table(table, tmp / "waymo" / component / f"{seg}.parquet")
    return {"root": str(tmp / "waymo"), "returns": [1, 2], "label_set": _label_set(tmp, range(23)),
            "source": f"written to the v2 schema: TOP 64 x 2,650, two returns, labels and pixel poses, {frames} frames"}


def _semanticposs(tmp: Path, frames: int = 10) -> Dict[str, Any]:
    rng = np.random.default_rng(0)
    seq = tmp / "poss" / "sequences" / "00"
    (seq / "tag").mkdir(parents=True)
    for f in range(frames):
        tag = rng.random(40 * 1800) < 0.9
        n = int(tag.sum())
        skio.write_points(seq / "velodyne" / f"{f:06d}.bin", rng.normal(size=(n, 3)) * 20, rng.uniform(0, 255, n))
        skio.write_labels(seq / "labels" / f"{f:06d}.label", rng.integers(0, 23, n).astype(np.uint32))
        tag.astype(np.uint8).tofile(seq / "tag" / f"{f:06d}.tag")
    skio.write_poses(seq / "poses.txt", np.stack([np.eye(4)] * frames))
    skio.write_calib(seq / "calib.txt")
    return {"root": str(tmp / "poss"), "sequences": ["00"], "label_set": _label_set(tmp, range(23)),
            "source": f"written to the layout: 40 x 1,800 tags, ~64,800 points, {frames} frames"}


def _parisluco3d(tmp: Path, frames: int = 10, points: int = 70_000) -> Dict[str, Any]:
    rng = np.random.default_rng(0)
    for f in range(frames):
        pts = (rng.normal(size=(points, 3)) * 20).astype(np.float32)
        write_ply(tmp / "pl3d" / "00" / "frames" / f"frame_{f:05d}.ply",
                  {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "intensity": rng.uniform(0, 255, points).astype(np.float32),
                   "timestamp": np.sort(rng.uniform(0, 0.1, points)), "label": rng.integers(0, 45, points).astype(np.uint32)})
    return {"root": str(tmp / "pl3d"), "sequences": ["00"], "label_set": _label_set(tmp, range(45)),
            "source": f"written to the documented layout: {points:,} points a scan, {frames} frames"}


def _kitti(real: Path, _tmp: Path) -> Optional[Dict[str, Any]]:
    root = real / "kitti-hdl64-6f-sqsgv3"
    if not root.is_dir():
        return None
    return {"root": str(root), "sequences": ["00"], "source": "real KITTI HDL-64E scans (~124k points), 6 frames"}


def _pandaset(real: Path, sensor: str) -> Optional[Dict[str, Any]]:
    root = real / "pandaset-002-40f"
    if not root.is_dir():
        return None
    return {"root": str(root), "sequences": ["002"], "sensor": sensor,
            "source": "real PandaSet sequence 002, 40 frames (gzip + pickle decode)"}


def time_reader(dataset: Dataset, repeats: int) -> Dict[str, float]:
    """Per-scan cost over every frame of every sequence: ``repeats`` passes after one warm-up pass.

    ``ms_per_scan`` is the fastest pass (the cost with the least interference from other processes on a
    shared machine), ``ms_per_scan_median`` the median pass; ``scans_per_s`` follows the fastest.
    """
    frames = [(s, f) for s in dataset.sequences() for f in dataset.frame_ids(s)]
    for s, f in frames:
        dataset.read(s, f)
    points, passes = 0, []
    for _ in range(repeats):
        start = time.perf_counter()
        for s, f in frames:
            points += len(dataset.read(s, f))
        passes.append((time.perf_counter() - start) / len(frames))
    best = min(passes)
    return {"scans": repeats * len(frames), "points_per_scan": points / (repeats * len(frames)),
            "ms_per_scan": 1000 * best, "ms_per_scan_median": 1000 * float(np.median(passes)),
            "scans_per_s": 1 / best}


def main(argv: Optional[List[str]] = None) -> Dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--real", type=Path, default=ROOT.parent / "shared" / "data" / "real")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    registry = Registry.discover()
    load = os.getloadavg()
    waymo_files: Dict[str, Any] = {}

    def waymo(tmp: Path, **settings: Any) -> Dict[str, Any]:
        """The three Waymo settings read the same files: written once (~1 s each), in the first one's folder."""
        if not waymo_files:
            waymo_files.update(_waymo(tmp))
        return dict(waymo_files, **settings)

    # label -> (reader, its arguments from (real-data folder, scratch folder))
    setups: Dict[str, Tuple[str, Callable[[Path, Path], Optional[Dict[str, Any]]]]] = {
        "semantickitti": ("semantickitti", _kitti), "semantickitti32": ("semantickitti32", _kitti),
        "nuscenes": ("nuscenes", _nuscenes), "waymo": ("waymo", lambda _r, t: waymo(t, returns=[1])),
        "waymo, no de-skew": ("waymo", lambda _r, t: waymo(t, returns=[1], deskew=False)),
        "waymo, both returns": ("waymo", lambda _r, t: waymo(t)),
        "semanticposs": ("semanticposs", lambda _r, t: _semanticposs(t)),
        "parisluco3d": ("parisluco3d", lambda _r, t: _parisluco3d(t)),
        "pandaset pandar64": ("pandaset", lambda r, _t: _pandaset(r, "pandar64")),
        "pandaset pandar_gt": ("pandaset", lambda r, _t: _pandaset(r, "pandar_gt")),
    }
    results: Dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp_dir:
        for label, (name, setup) in setups.items():
            if name not in registry.names("dataset"):
                log.info("%-16s not registered here, skipped", name)
                continue
            tmp = Path(tmp_dir) / label.replace(" ", "_")
            tmp.mkdir()
            kwargs = setup(args.real, tmp)
            if kwargs is None:
                log.info("%-16s its real files are not under %s, skipped", label, args.real)
                continue
            source = kwargs.pop("source")
            dataset = registry.get("dataset", name).cls(**kwargs)
            results[label] = dict(time_reader(dataset, args.repeats), source=source)
    load_after = os.getloadavg()
    log.info("load average before the runs: %s, after: %s", " ".join(f"{x:.1f}" for x in load),
             " ".join(f"{x:.1f}" for x in load_after))
    log.info("| reader | scans/s | ms/scan (fastest pass) | ms/scan (median pass) | points/scan | files |")
    log.info("|---|---|---|---|---|---|")
    for name, r in results.items():
        log.info("| `%s` | %.1f | %.1f | %.1f | %s | %s |", name, r["scans_per_s"], r["ms_per_scan"],
                 r["ms_per_scan_median"], f"{r['points_per_scan']:,.0f}", r["source"])
    if args.out is not None:
        args.out.write_text(json.dumps({"load_average": load, "load_average_after": load_after, "readers": results},
                                         indent=2))
    return results


if __name__ == "__main__":
    main()
