"""Waymo v2 reader on parquet files this test writes to the published v2 schema (no real segment is
available here): range image -> points geometry, labels, poses, a write -> read round trip, bad input."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow", reason="pyarrow (labelprop[waymo]) is not installed")
import pyarrow.parquet as pq  # noqa: E402

from test_datasets_common import label_set_yaml  # noqa: E402

from labelprop.datasets.waymo import WaymoDataset, beam_inclinations  # noqa: E402
from labelprop.errors import ConfigError, DataError  # noqa: E402

SEGMENT = "10023947602400723454_1120_000_1140_000"
H, W = 64, 120


def _yaw(deg: float, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    a = np.radians(deg)
    out = np.eye(4)
    out[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    out[:3, 3] = t
    return out


def _write(path: Path, columns: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(columns), path)


def write_segment(root: Path, frames: int = 3, seed: int = 0, labels_every: int = 2, values: bool = True,
                  extrinsic: np.ndarray | None = None) -> dict:
    """lidar (TOP + FRONT rows, two returns), lidar_calibration, vehicle_pose, lidar_segmentation (every
    ``labels_every`` frame), in the v2 column names and types; frames written out of time order."""
    rng = np.random.default_rng(seed)
    extrinsic = _yaw(30.0, (1.43, 0.0, 2.18)) if extrinsic is None else extrinsic
    times = [1_557_000_000_000_000 + 100_000 * f for f in range(frames)]
    order = list(rng.permutation(frames))
    truth = {"times": times, "images": {}, "labels": {}, "world": {}, "extrinsic": extrinsic}
    lidar = {k: [] for k in ("key.segment_context_name", "key.frame_timestamp_micros", "key.laser_name",
                             "[LiDARComponent].range_image_return1.values", "[LiDARComponent].range_image_return1.shape",
                             "[LiDARComponent].range_image_return2.values", "[LiDARComponent].range_image_return2.shape")}
    seg = {k: [] for k in ("key.segment_context_name", "key.frame_timestamp_micros", "key.laser_name",
                           "[LiDARSegmentationLabelComponent].range_image_return1.values",
                           "[LiDARSegmentationLabelComponent].range_image_return1.shape",
                           "[LiDARSegmentationLabelComponent].range_image_return2.values",
                           "[LiDARSegmentationLabelComponent].range_image_return2.shape")}
    pose = {"key.segment_context_name": [], "key.frame_timestamp_micros": [],
            "[VehiclePoseComponent].world_from_vehicle.transform": []}
    for f in order:
        t = times[f]
        for laser in (1, 2):
            images = []
            for _ in (1, 2):
                img = np.zeros((H, W, 4), np.float32)
                valid = rng.random((H, W)) < 0.7
                img[..., 0] = np.where(valid, rng.uniform(1, 75, (H, W)), -1.0)
                img[..., 1] = rng.uniform(0, 1, (H, W))
                img[..., 2] = rng.uniform(0, 1, (H, W))
                img[..., 3] = -1.0
                images.append(img)
            lidar["key.segment_context_name"].append(SEGMENT)
            lidar["key.frame_timestamp_micros"].append(t)
            lidar["key.laser_name"].append(laser)
            for r, img in enumerate(images, 1):
                lidar[f"[LiDARComponent].range_image_return{r}.values"].append(img.reshape(-1).tolist())
                lidar[f"[LiDARComponent].range_image_return{r}.shape"].append([H, W, 4])
            if laser == 1:
                truth["images"][f] = images
        if f % labels_every == 0:
            lab = [np.stack([rng.integers(0, 50, (H, W)), rng.integers(0, 23, (H, W))], -1).astype(np.int32)
                   for _ in (1, 2)]
            truth["labels"][f] = lab
            seg["key.segment_context_name"].append(SEGMENT)
            seg["key.frame_timestamp_micros"].append(t)
            seg["key.laser_name"].append(1)
            for r, img in enumerate(lab, 1):
                seg[f"[LiDARSegmentationLabelComponent].range_image_return{r}.values"].append(img.reshape(-1).tolist())
                seg[f"[LiDARSegmentationLabelComponent].range_image_return{r}.shape"].append([H, W, 2])
        world = _yaw(5.0 * f, (10.0 * f, 2.0, 0.3))
        truth["world"][f] = world
        pose["key.segment_context_name"].append(SEGMENT)
        pose["key.frame_timestamp_micros"].append(t)
        pose["[VehiclePoseComponent].world_from_vehicle.transform"].append(world.reshape(-1).tolist())
    f32, i32 = pa.list_(pa.float32()), pa.list_(pa.int32())
    _write(root / "lidar" / f"{SEGMENT}.parquet", {
        "key.segment_context_name": pa.array(lidar["key.segment_context_name"], pa.string()),
        "key.frame_timestamp_micros": pa.array(lidar["key.frame_timestamp_micros"], pa.int64()),
        "key.laser_name": pa.array(lidar["key.laser_name"], pa.int8()),
        **{k: pa.array(v, f32 if k.endswith("values") else i32) for k, v in lidar.items() if k.startswith("[")}})
    _write(root / "lidar_segmentation" / f"{SEGMENT}.parquet", {
        "key.segment_context_name": pa.array(seg["key.segment_context_name"], pa.string()),
        "key.frame_timestamp_micros": pa.array(seg["key.frame_timestamp_micros"], pa.int64()),
        "key.laser_name": pa.array(seg["key.laser_name"], pa.int8()),
        **{k: pa.array(v, i32) for k, v in seg.items() if k.startswith("[")}})
    _write(root / "vehicle_pose" / f"{SEGMENT}.parquet", {
        "key.segment_context_name": pa.array(pose["key.segment_context_name"], pa.string()),
        "key.frame_timestamp_micros": pa.array(pose["key.frame_timestamp_micros"], pa.int64()),
        "[VehiclePoseComponent].world_from_vehicle.transform":
            pa.array(pose["[VehiclePoseComponent].world_from_vehicle.transform"], pa.list_(pa.float64()))})
    incl = np.sort(np.radians(rng.uniform(-17.6, 2.4, H)))
    truth["inclinations"] = incl if values else None
    truth["min"], truth["max"] = float(incl[0]), float(incl[-1])
    calib = {
        "key.segment_context_name": pa.array([SEGMENT, SEGMENT], pa.string()),
        "key.laser_name": pa.array([1, 2], pa.int8()),
        "[LiDARCalibrationComponent].extrinsic.transform":
            pa.array([extrinsic.reshape(-1).tolist(), np.eye(4).reshape(-1).tolist()], pa.list_(pa.float64())),
        "[LiDARCalibrationComponent].beam_inclination.min": pa.array([float(incl[0]), -0.3], pa.float64()),
        "[LiDARCalibrationComponent].beam_inclination.max": pa.array([float(incl[-1]), 0.3], pa.float64()),
    }
    if values:
        calib["[LiDARCalibrationComponent].beam_inclination.values"] = pa.array(
            [incl.tolist(), None], pa.list_(pa.float64()))
    _write(root / "lidar_calibration" / f"{SEGMENT}.parquet", calib)
    return truth


@pytest.fixture
def fixture_set(tmp_path) -> str:
    return label_set_yaml(tmp_path / "w.yaml", {0: None, 1: "car", 18: "road"}, ["car"])


def test_range_image_geometry_labels_poses(tmp_path, fixture_set):
    truth = write_segment(tmp_path / "training")
    ds = WaymoDataset(root=str(tmp_path / "training"), label_set=fixture_set, returns=[1, 2])
    assert ds.sequences() == [SEGMENT] and ds.frame_ids(SEGMENT) == [0, 1, 2]
    ext = truth["extrinsic"]
    expected_poses = np.stack([truth["world"][f] @ ext for f in range(3)])
    np.testing.assert_allclose(ds.poses(SEGMENT), expected_poses, atol=1e-12)
    # row 0 is the top beam: the calibrated (ascending) inclinations reversed
    incl = truth["inclinations"][::-1]
    az_vehicle = ((W - np.arange(W) - 0.5) / W * 2 - 1) * np.pi
    for f in range(3):
        scan = ds.read(SEGMENT, f)
        np.testing.assert_allclose(scan.pose, expected_poses[f], atol=1e-12)
        offset = 0
        for r in (0, 1):
            img = truth["images"][f][r]
            valid = img[..., 0] > 0
            rows, cols = np.nonzero(valid)
            n = len(rows)
            pts = scan.points[offset:offset + n].astype(np.float64)
            np.testing.assert_allclose(np.linalg.norm(pts, axis=1), img[..., 0][valid], rtol=1e-5)
            np.testing.assert_allclose(np.arcsin(pts[:, 2] / np.linalg.norm(pts, axis=1)), incl[rows], atol=1e-5)
            # the columns index the vehicle-frame azimuth: the lidar's 30 degree yaw is taken off
            veh = pts @ ext[:3, :3].T
            d = np.angle(np.exp(1j * (np.arctan2(veh[:, 1], veh[:, 0]) - az_vehicle[cols])))
            assert np.abs(d).max() < 1e-5
            assert np.array_equal(scan.ring[offset:offset + n], rows)
            np.testing.assert_array_equal(scan.intensity[offset:offset + n], img[..., 1][valid])
            if f in truth["labels"]:
                lab = truth["labels"][f][r]
                assert np.array_equal(scan.raw_labels[offset:offset + n] & 0xFFFF, lab[..., 1][valid])
                assert np.array_equal(scan.raw_labels[offset:offset + n] >> 16, lab[..., 0][valid])
                sem = lab[..., 1][valid]
                assert np.array_equal(scan.labels[offset:offset + n], np.select([sem == 1, sem == 18], [0, 1], -1))
            offset += n
        assert offset == len(scan)
        assert (scan.labels is None) == (f not in truth["labels"])


def test_round_trip_sensor_points(tmp_path, fixture_set):
    """Points placed at pixel centres, written as a range image, read back where they were."""
    root = tmp_path / "rt"
    ext = _yaw(-75.0, (0.5, -0.2, 1.9))
    truth = write_segment(root, frames=1, values=False, extrinsic=ext)
    ds = WaymoDataset(root=str(root), label_set=fixture_set)
    # no calibrated values: rows spread uniformly over [min, max] at their centres, top row first
    incl = beam_inclinations(H, None, truth["min"], truth["max"])
    step = (truth["max"] - truth["min"]) / H
    np.testing.assert_allclose(incl, truth["max"] - (np.arange(H) + 0.5) * step, atol=1e-12)
    scan = ds.read(SEGMENT, 0)
    img = truth["images"][0][0]
    rows, cols = np.nonzero(img[..., 0] > 0)
    elev = np.arcsin(scan.points[:, 2].astype(np.float64) / np.linalg.norm(scan.points.astype(np.float64), axis=1))
    assert np.array_equal(np.rint((truth["max"] - elev) / step - 0.5).astype(int), rows)
    # rebuild the image from the points: range, row from the inclination, column from the vehicle azimuth
    rng = np.linalg.norm(scan.points.astype(np.float64), axis=1)
    assert np.abs(rng - img[rows, cols, 0]).max() < 1e-4
    veh = scan.points.astype(np.float64) @ ext[:3, :3].T
    az = np.arctan2(veh[:, 1], veh[:, 0])
    col = np.floor((1 - (az / np.pi + 1) / 2) * W).astype(int) % W
    assert np.array_equal(col, cols)


def test_missing_pose_component_and_other_laser(tmp_path, fixture_set):
    root = tmp_path / "w"
    write_segment(root, frames=2)
    (root / "vehicle_pose" / f"{SEGMENT}.parquet").unlink()
    ds = WaymoDataset(root=str(root), label_set=fixture_set, laser="FRONT")
    scan = ds.read(SEGMENT, 0)
    assert scan.pose is None and scan.labels is None and len(scan) > 0   # labels are TOP only
    with pytest.raises(DataError, match="vehicle_pose.*odometry=kiss_icp"):
        ds.poses(SEGMENT)


def test_bad_input(tmp_path, fixture_set, monkeypatch):
    root = tmp_path / "w"
    write_segment(root, frames=2)
    with pytest.raises(ConfigError, match="dataset.laser='MIDDLE'"):
        WaymoDataset(root=str(root), label_set=fixture_set, laser="MIDDLE")
    with pytest.raises(ConfigError, match="dataset.returns"):
        WaymoDataset(root=str(root), label_set=fixture_set, returns=[3])
    with pytest.raises(DataError, match="lidar/nope.parquet: component file is missing"):
        WaymoDataset(root=str(root), label_set=fixture_set, segments=["nope"])
    with pytest.raises(DataError, match="lidar: folder is missing"):
        WaymoDataset(root=str(tmp_path), label_set=fixture_set)
    # a label image that does not match its range image
    seg = pq.read_table(root / "lidar_segmentation" / f"{SEGMENT}.parquet").to_pydict()
    col = "[LiDARSegmentationLabelComponent].range_image_return1"
    seg[f"{col}.values"] = [v[: (H - 1) * W * 2] for v in seg[f"{col}.values"]]
    seg[f"{col}.shape"] = [[H - 1, W, 2] for _ in seg[f"{col}.shape"]]
    pq.write_table(pa.table(seg), root / "lidar_segmentation" / f"{SEGMENT}.parquet")
    with pytest.raises(DataError, match="does not match the range image"):
        WaymoDataset(root=str(root), label_set=fixture_set).read(SEGMENT, 0)
    seg[f"{col}.shape"] = [[H, W, 2] for _ in seg[f"{col}.shape"]]
    pq.write_table(pa.table(seg), root / "lidar_segmentation" / f"{SEGMENT}.parquet")
    with pytest.raises(DataError, match="values for shape"):
        WaymoDataset(root=str(root), label_set=fixture_set).read(SEGMENT, 0)
    (root / "lidar_calibration" / f"{SEGMENT}.parquet").unlink()
    with pytest.raises(DataError, match="lidar_calibration.*component file is missing"):
        WaymoDataset(root=str(root), label_set=fixture_set)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(ConfigError, match=r"pip install 'labelprop\[waymo\]'"):
        WaymoDataset(root=str(root), label_set=fixture_set)


def test_shipped_waymo_label_set(tmp_path):
    from labelprop.labelsets import available_label_sets

    if "waymo" not in available_label_sets():
        pytest.skip("the shipped waymo label set is not in this checkout (it comes with the label-set YAMLs)")
    truth = write_segment(tmp_path / "w", frames=1)
    ds = WaymoDataset(root=str(tmp_path / "w"))
    scan = ds.read(SEGMENT, 0)
    sem = scan.raw_labels & 0xFFFF
    assert ds.label_set.num_classes == 22 and 0 in truth["labels"]
    assert np.all(scan.labels[sem == 0] == -1)
    assert np.array_equal(scan.labels[sem > 0], sem[sem > 0].astype(np.int64) - 1)   # class order = raw id - 1
    assert ds.label_set.classes[int(scan.labels[sem == 18][0])] == "road"


def _write_pixel_poses(root: Path, truth: dict, shift_per_column: float) -> None:
    """lidar_pose (TOP, return 1): every pixel at its frame's vehicle pose, shifted along world x by
    ``shift_per_column`` metres per column (a vehicle that moved during the sweep)."""
    images = []
    for f, t in enumerate(truth["times"]):
        world = truth["world"][f]
        img = np.zeros((H, W, 6), np.float32)
        img[..., 2] = np.arctan2(world[1, 0], world[0, 0])           # yaw (the test poses only turn about z)
        img[..., 3:] = world[:3, 3]
        img[..., 3] += shift_per_column * np.arange(W)[None, :]
        images.append(img)
    _write_pose_images(root, truth, images)


def _write_pose_images(root: Path, truth: dict, images: list) -> None:
    """lidar_pose (TOP, return 1): one ``(H, W, 6)`` roll, pitch, yaw, x, y, z image per frame."""
    values = [img.reshape(-1).tolist() for img in images]
    shapes = [[H, W, 6]] * len(images)
    n = len(truth["times"])
    _write(root / "lidar_pose" / f"{SEGMENT}.parquet", {
        "key.segment_context_name": pa.array([SEGMENT] * n, pa.string()),
        "key.frame_timestamp_micros": pa.array(truth["times"], pa.int64()),
        "key.laser_name": pa.array([1] * n, pa.int8()),
        "[LiDARPoseComponent].range_image_return1.values": pa.array(values, pa.list_(pa.float32())),
        "[LiDARPoseComponent].range_image_return1.shape": pa.array(shapes, pa.list_(pa.int32()))})


def test_deskew_with_per_pixel_poses(tmp_path, fixture_set):
    root = tmp_path / "w"
    truth = write_segment(root, frames=2)
    raw = WaymoDataset(root=str(root), label_set=fixture_set, returns=[1, 2], deskew=False)
    _write_pixel_poses(root, truth, 0.0)
    still = WaymoDataset(root=str(root), label_set=fixture_set, returns=[1, 2])
    for f in (0, 1):                                                   # pixel poses = the frame pose: no change
        np.testing.assert_allclose(still.read(SEGMENT, f).points, raw.read(SEGMENT, f).points, atol=2e-4)
    _write_pixel_poses(root, truth, 0.01)
    moved = WaymoDataset(root=str(root), label_set=fixture_set, returns=[1, 2])
    ext = truth["extrinsic"]
    for f in (0, 1):
        scan, before = moved.read(SEGMENT, f), raw.read(SEGMENT, f)
        cols = np.concatenate([np.nonzero(truth["images"][f][r][..., 0] > 0)[1] for r in (0, 1)])
        shift = np.zeros((len(cols), 3))
        shift[:, 0] = 0.01 * cols                                      # world-frame displacement of each point
        expected = before.points + shift @ (truth["world"][f][:3, :3] @ ext[:3, :3])  # rotated into the lidar frame
        np.testing.assert_allclose(scan.points, expected, atol=2e-4)


def test_deskew_rotation_order_matches_rz_ry_rx():
    from scipy.spatial.transform import Rotation

    from labelprop.datasets.waymo import deskew

    rng = np.random.default_rng(3)
    pts = rng.normal(size=(50, 3)).astype(np.float32) * 10
    pose = np.c_[rng.uniform(-0.1, 0.1, (50, 2)), rng.uniform(-np.pi, np.pi, 50), rng.normal(size=(50, 3)) * 5]
    ext, frame = _yaw(20.0, (1.0, 0.2, 2.0)), _yaw(-40.0, (3.0, 4.0, 0.5))
    rot = Rotation.from_euler("ZYX", pose[:, [2, 1, 0]]).as_matrix()          # intrinsic z-y-x = Rz Ry Rx
    veh = pts.astype(np.float64) @ ext[:3, :3].T + ext[:3, 3]
    world = np.einsum("nij,nj->ni", rot, veh) + pose[:, 3:]
    back = np.linalg.inv(frame @ ext)
    np.testing.assert_allclose(deskew(pts, pose, ext, frame), world @ back[:3, :3].T + back[:3, 3], atol=1e-4)


def _realistic_deskew_input(n: int, seed: int = 4):
    """Points out to 75 m and per-point poses of a car turning and moving ~1.5 m in a sweep, kilometres
    from the world origin (where float32 world coordinates would lose millimetres)."""
    rng = np.random.default_rng(seed)
    r, az, el = rng.uniform(1, 75, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.31, 0.04, n)
    pts = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], 1).astype(np.float32)
    frame = _yaw(143.0, (4123.4, -2876.2, 35.1))
    s = rng.uniform(-0.5, 0.5, n)
    pose = np.c_[rng.normal(0, 0.003, (n, 2)), np.radians(143.0) + 0.05 * s,
                 4123.4 + 1.5 * s, -2876.2 + 0.4 * s, 35.1 + 0.01 * s].astype(np.float32)
    return pts, pose, _yaw(30.0, (1.43, 0.0, 2.18)), frame


def test_deskew_fast_path_matches_the_reference():
    """The float32 plane-rotation de-skew against the float64 per-point-matrix reference. Tolerance
    0.1 mm: float32 rounds a 75 m coordinate to 4-8 um per operation and the fast path chains about
    ten; the shifts are taken relative to the frame's position, so kilometre world coordinates cost
    nothing (done in float32 they would cost millimetres)."""
    from labelprop.datasets.waymo import deskew, deskew_reference

    pts, pose, ext, frame = _realistic_deskew_input(20_000)
    fast, ref = deskew(pts, pose, ext, frame), deskew_reference(pts, pose, ext, frame)
    assert fast.dtype == np.float32 and fast.shape == pts.shape
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-4)
    # and the motion is real: de-skewing moved the points by centimetres to metres
    assert np.median(np.linalg.norm(ref - pts, axis=1)) > 0.1


def test_reader_deskew_matches_the_reference_per_pixel(tmp_path, fixture_set):
    """The reader's de-skewed points are the reference transform of its raw points with each pixel's
    own pose (random roll, pitch, yaw and position per pixel), both returns, in the scan's order."""
    from labelprop.datasets.waymo import deskew_reference

    root = tmp_path / "w"
    truth = write_segment(root, frames=2)
    rng = np.random.default_rng(5)
    images = []
    for f in range(2):
        img = np.zeros((H, W, 6), np.float32)
        world = truth["world"][f]
        img[..., :2] = rng.normal(0, 0.02, (H, W, 2))
        img[..., 2] = np.arctan2(world[1, 0], world[0, 0]) + rng.normal(0, 0.05, (H, W))
        img[..., 3:] = world[:3, 3] + rng.normal(0, 1.0, (H, W, 3))
        images.append(img)
    _write_pose_images(root, truth, images)
    raw = WaymoDataset(root=str(root), label_set=fixture_set, returns=[1, 2], deskew=False)
    moved = WaymoDataset(root=str(root), label_set=fixture_set, returns=[1, 2])
    for f in range(2):
        before, scan = raw.read(SEGMENT, f), moved.read(SEGMENT, f)
        pixel = np.concatenate([np.flatnonzero(truth["images"][f][r][..., 0] > 0) for r in (0, 1)])
        expected = deskew_reference(before.points, images[f].reshape(-1, 6)[pixel], truth["extrinsic"],
                                    truth["world"][f])
        np.testing.assert_allclose(scan.points, expected, rtol=0, atol=1e-4)
        for name in ("intensity", "ring", "raw_labels", "labels"):
            a, b = getattr(scan, name), getattr(before, name)
            assert (a is None and b is None) or np.array_equal(a, b)
