"""The PandaSet reader on the real sequence 002 (40 frames, both sensors), and its errors on written files."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import REAL_DATA, run_in_process

pd = pytest.importorskip("pandas", reason="dataset=pandaset needs pandas (pip install 'labelprop[pandaset]')")

REAL_PANDASET = REAL_DATA / "pandaset-002-40f"
# Frame 00 of the real sequence (the dataset README): rows per sensor.
FRAME0_POINTS = {"pandar64": 106_169, "pandar_gt": 60_599}


@pytest.fixture
def real_pandaset() -> Path:
    """The 40 real PandaSet frames of sequence 002; read in place, never copied."""
    if not (REAL_PANDASET / "002" / "lidar" / "00.pkl.gz").is_file():
        pytest.skip(f"PandaSet frames not found at {REAL_PANDASET} "
                    "(set LABELPROP_REAL_DATA to the folder holding them)")
    return REAL_PANDASET


def _dataset(root: Path, sensor: str, **kw):
    from labelprop.datasets.pandaset import PandaSetDataset

    return PandaSetDataset(root=str(root), sequences=["002"], sensor=sensor, **kw)


@pytest.mark.parametrize("sensor", ["pandar64", "pandar_gt"])
def test_real_frame_counts_and_labels_per_sensor(real_pandaset, sensor):
    ds = _dataset(real_pandaset, sensor)
    assert ds.frame_ids("002") == list(range(40))
    scan = ds.read("002", 0)
    assert len(scan) == FRAME0_POINTS[sensor]
    assert scan.file_points == sum(FRAME0_POINTS.values())
    assert len(scan.labels) == len(scan) == len(scan.raw_labels) == len(scan.intensity) == len(scan.timestamps)
    assert scan.points.dtype == np.float32 and scan.labels.dtype == np.int64
    # every raw class id is one of PandaSet's 1..42 and the rows picked are this sensor's
    assert scan.raw_labels.min() >= 1 and scan.raw_labels.max() <= 42
    lidar = pd.read_pickle(real_pandaset / "002" / "lidar" / "00.pkl.gz")
    np.testing.assert_array_equal(lidar["d"].to_numpy()[scan.file_index], 0 if sensor == "pandar64" else 1)
    # most points get a class of the label set (PandaSet's raw ids are almost all used)
    assert (scan.labels >= 0).mean() > 0.9
    # a sweep lasts about 0.1 s at 10 Hz; intensity is PandaSet's 0-255
    assert 0.05 < scan.timestamps.max() < 0.15 and scan.timestamps.min() == 0.0
    assert 0 <= scan.intensity.min() and scan.intensity.max() <= 255


def test_real_sensor_frames_are_sane(real_pandaset):
    p64 = _dataset(real_pandaset, "pandar64").read("002", 10)
    gt = _dataset(real_pandaset, "pandar_gt").read("002", 10)
    r64 = np.linalg.norm(p64.points, axis=1)
    rgt = np.linalg.norm(gt.points, axis=1)
    # a rotating 64-beam: all around the sensor, a handful of metres to ~200 m
    azimuth = np.degrees(np.arctan2(p64.points[:, 1], p64.points[:, 0]))
    assert np.histogram(azimuth, bins=12, range=(-180, 180))[0].min() > 0.02 * len(azimuth)
    assert 3 < np.median(r64) < 40 and r64.max() < 250
    # the road (raw id 7) lies below the sensor origin and within 20 m spans under a metre of height (slope, tilt)
    road = p64.points[(p64.raw_labels == 7) & (r64 < 20)]
    assert -2.5 < np.median(road[:, 2]) < 0 and np.percentile(road[:, 2], 90) - np.percentile(road[:, 2], 10) < 1.5
    # the PandarGT looks ahead, along the pose frame's +y: a cone about that axis
    ang = np.degrees(np.arctan2(gt.points[:, 0], gt.points[:, 1]))
    assert np.percentile(np.abs(ang), 99) < 40
    assert abs(np.median(ang)) < 5
    assert 2 < np.median(rgt) < 60 and rgt.max() < 350
    # both sensors see the same street: the PFF scan lands on the P64 scan in the world frame
    world_gt = gt.points.astype(np.float64) @ gt.pose[:3, :3].T + gt.pose[:3, 3]
    world_64 = p64.points.astype(np.float64) @ p64.pose[:3, :3].T + p64.pose[:3, 3]
    from scipy.spatial import cKDTree

    d, _ = cKDTree(world_64).query(world_gt[::20])
    assert np.median(d) < 0.3


def test_real_poses_exposed_for_odometry(real_pandaset):
    ds = _dataset(real_pandaset, "pandar_gt", first_frame=5, num_frames=10)
    poses = ds.poses("002")
    assert poses.shape == (10, 4, 4)
    np.testing.assert_allclose(poses[0], ds.read("002", 5).pose)
    rot = poses[:, :3, :3]
    np.testing.assert_allclose(rot @ rot.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rot.shape), atol=1e-9)
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert (steps < 3.0).all()  # 10 Hz: under 30 m/s


@pytest.mark.parametrize("sensor", ["pandar64", "pandar_gt"])
def test_real_fast_read_matches_the_reference_path(real_pandaset, sensor):
    """The one-call inflate and per-coordinate transform give the scan of the plain path
    (``pandas.read_pickle`` on the file, homogeneous ``inv(pose)``): the same rows in the same order,
    the same labels, intensities and times; points within 0.1 mm (both are float64 to ~1e-13 m, then
    rounded to float32, whose step at PandaSet's 300 m reach is 3e-5 m)."""
    ds = _dataset(real_pandaset, sensor)
    for frame in (0, 13, 26, 39):
        fast, ref = ds.read("002", frame), ds.read_reference("002", frame)
        for name in ("file_index", "raw_labels", "labels", "intensity", "timestamps"):
            np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
        np.testing.assert_allclose(fast.points, ref.points, rtol=0, atol=1e-4)
        np.testing.assert_array_equal(fast.pose, ref.pose)
        assert fast.file_points == ref.file_points and len(fast) == len(ref)


def test_reference_path_is_the_devkit_reading(real_pandaset):
    """The reference itself, against the data read independently: frame 7's Pandar64 rows of the
    DataFrame, through the inverse of ``poses.json``'s entry 7 as a rotation and a translation."""
    ds = _dataset(real_pandaset, "pandar64")
    scan = ds.read_reference("002", 7)
    lidar = pd.read_pickle(real_pandaset / "002" / "lidar" / "07.pkl.gz")
    mine = lidar[lidar["d"] == 0]
    entry = json.loads((real_pandaset / "002" / "lidar" / "poses.json").read_text())[7]
    from scipy.spatial.transform import Rotation

    q = entry["heading"]
    rot = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).as_matrix()
    t = np.array([entry["position"][k] for k in "xyz"])
    expected = (mine[["x", "y", "z"]].to_numpy() - t) @ rot  # rot.T applied to row vectors
    np.testing.assert_allclose(scan.points, expected, rtol=0, atol=1e-4)
    np.testing.assert_array_equal(scan.file_index, np.flatnonzero(lidar["d"].to_numpy() == 0))
    np.testing.assert_array_equal(scan.intensity, mine["i"].to_numpy().astype(np.float32))


@pytest.mark.slow
@pytest.mark.parametrize("sensor", ["pandar64", "pandar_gt"])
def test_real_ground_truth_propagation_end_to_end(real_pandaset, sensor, tmp_path, monkeypatch, capsys):
    # labelprop-infer's main in this process: the same run without a ~5 s interpreter start
    out = tmp_path / "run"
    res = run_in_process(["labelprop-infer", "dataset=pandaset", f"dataset.root={real_pandaset}",
                          'dataset.sequences=["002"]', f"dataset.sensor={sensor}", "dataset.num_frames=12",
                          "segmenter=ground_truth", "progress=false", f"hydra.run.dir={out}"], monkeypatch, capsys)
    assert res.returncode == 0, res.stderr[-2000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"] == 12 and metrics["label_set"] == "pandaset"
    assert metrics["propagation"]["accuracy"] >= 0.95
    assert metrics["propagation"]["coverage"] > 0.3
    pred = np.fromfile(out / "sequences" / "002" / "predictions" / "000011.label", dtype=np.uint32)
    lidar = pd.read_pickle(real_pandaset / "002" / "lidar" / "11.pkl.gz")
    assert len(pred) == len(lidar)  # one entry per row of the PandaSet file, 0 for the other sensor's rows
    other = lidar["d"].to_numpy() != (0 if sensor == "pandar64" else 1)
    assert (pred[other] == 0).all() and (pred[~other] > 0).mean() > 0.9


# ----- bad input: one clear line each -------------------------------------------------------------------------
def _write_sequence(root: Path, n: int = 50, labels: int | None = None) -> Path:
    """One frame in PandaSet's layout, written with pandas: n points per sensor, a pose at the origin."""
    rng = np.random.default_rng(0)
    seq = root / "002"
    (seq / "lidar").mkdir(parents=True)
    (seq / "annotations" / "semseg").mkdir(parents=True)
    frame = pd.DataFrame({"x": rng.uniform(-5, 5, 2 * n), "y": rng.uniform(-5, 5, 2 * n),
                          "z": rng.uniform(-1, 1, 2 * n),
                          "i": rng.uniform(0, 255, 2 * n), "t": 1000.0 + rng.uniform(0, 0.1, 2 * n),
                          "d": np.repeat([0, 1], n)})
    frame.to_pickle(seq / "lidar" / "00.pkl.gz")
    pd.DataFrame({"class": np.full(2 * n if labels is None else labels, 7)}).to_pickle(
        seq / "annotations" / "semseg" / "00.pkl.gz")
    (seq / "lidar" / "poses.json").write_text(json.dumps([{"position": {"x": 0, "y": 0, "z": 0},
                                                           "heading": {"w": 1, "x": 0, "y": 0, "z": 0}}]))
    return root


def test_written_frame_round_trip(tmp_path):
    root = _write_sequence(tmp_path / "ps")
    scan = _dataset(root, "pandar64").read("002", 0)
    frame = pd.read_pickle(root / "002" / "lidar" / "00.pkl.gz")
    np.testing.assert_allclose(scan.points, frame[["x", "y", "z"]].to_numpy()[:50], atol=1e-5)  # identity pose
    np.testing.assert_array_equal(scan.raw_labels, 7)


def test_gzip_members_split_inside_the_pickle_still_read(tmp_path):
    """The fast inflate reads a file's first gzip member: a pickle cut across two members (a file
    concatenated by hand) falls back to the whole-file decode and reads the same frame; so does a
    file with a second member after a complete pickle (which no unpickler reads)."""
    from labelprop.datasets.pandaset import inflate_first_member
    from labelprop.errors import DataError

    root = _write_sequence(tmp_path / "ps")
    path = root / "002" / "lidar" / "00.pkl.gz"
    before = _dataset(root, "pandar64").read("002", 0)
    data = gzip.decompress(path.read_bytes())
    assert inflate_first_member(path.read_bytes()) == data
    half = len(data) // 2
    split, trailing = gzip.compress(data[:half]) + gzip.compress(data[half:]), gzip.compress(data) + gzip.compress(b"x")
    for written in (split, trailing):
        path.write_bytes(written)
        after = _dataset(root, "pandar64").read("002", 0)
        np.testing.assert_array_equal(after.points, before.points)
        np.testing.assert_array_equal(after.raw_labels, before.raw_labels)
    # a corrupt trailer (size or CRC) is refused, never read short
    good = gzip.compress(data)
    for bad in (good[:-4] + (2**31).to_bytes(4, "little"), good[:-8] + b"\0\0\0\0" + good[-4:]):
        path.write_bytes(bad)
        with pytest.raises(DataError, match=r"00\.pkl\.gz: not a readable pickled DataFrame"):
            _dataset(root, "pandar64").read("002", 0)


def test_unknown_sensor(tmp_path):
    from labelprop.errors import ConfigError

    with pytest.raises(ConfigError, match="dataset.sensor='velodyne': choose one of pandar64, pandar_gt"):
        _dataset(_write_sequence(tmp_path / "ps"), "velodyne")


def test_label_count_mismatch_names_file(tmp_path):
    from labelprop.errors import DataError

    ds = _dataset(_write_sequence(tmp_path / "ps", labels=99), "pandar_gt")
    with pytest.raises(DataError, match=r"semseg/00\.pkl\.gz: 99 labels but 00\.pkl\.gz has 100 points"):
        ds.read("002", 0)


def test_missing_files_name_them(tmp_path):
    from labelprop.errors import DataError

    root = _write_sequence(tmp_path / "ps")
    with pytest.raises(DataError, match=r"003/lidar: folder is missing"):
        _dataset(root, "pandar64").__class__(root=str(root), sequences=["003"])
    (root / "002" / "lidar" / "poses.json").unlink()
    with pytest.raises(DataError, match=r"poses\.json: file is missing"):
        _dataset(root, "pandar64").read("002", 0)
    shutil.copy(root / "002" / "lidar" / "00.pkl.gz", root / "002" / "lidar" / "01.pkl.gz")
    (root / "002" / "lidar" / "00.pkl.gz").write_bytes(gzip.compress(b"not a pickle"))
    with pytest.raises(DataError, match=r"00\.pkl\.gz: not a readable pickled DataFrame"):
        _dataset(root, "pandar64").read("002", 0)


def test_missing_pandas_is_one_line(monkeypatch, tmp_path):
    import builtins

    from labelprop.errors import ConfigError

    real_import = builtins.__import__

    def no_pandas(name, *args, **kwargs):
        if name == "pandas" or name.startswith("pandas."):
            raise ImportError("No module named 'pandas'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pandas)
    with pytest.raises(ConfigError, match=r"pip install 'labelprop\[pandaset\]'"):
        _dataset(tmp_path, "pandar64")


def test_cli_error_is_one_line(tmp_path, monkeypatch, capsys):
    res = run_in_process(["labelprop-infer", "dataset=pandaset", f"dataset.root={_write_sequence(tmp_path / 'ps')}",
                          'dataset.sequences=["002"]', "dataset.sensor=pff", f"hydra.run.dir={tmp_path / 'run'}"],
                         monkeypatch, capsys)
    assert res.returncode != 0
    assert res.stderr.strip().splitlines()[-1] == (
        "labelprop: error: dataset.sensor='pff': choose one of pandar64, pandar_gt")
