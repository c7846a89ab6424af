"""SemanticKITTI reading and writing, including every bad input the reader must name."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from labelprop.datasets.semantickitti import SemanticKittiDataset
from labelprop.errors import DataError
from labelprop.io import semantickitti as skio


def test_real_scans_read(real_kitti):
    ds = SemanticKittiDataset(str(real_kitti), ["00"])
    assert ds.frame_ids("00") == [0, 1, 2, 3, 4, 5]
    scan = ds.read("00", 0)
    assert scan.points.dtype == np.float32 and scan.points.shape[1] == 3 and len(scan) > 100_000
    assert scan.labels is not None and scan.labels.dtype == np.int64
    assert scan.labels.min() >= -1 and scan.labels.max() < 19
    assert ds.read("00", 4).labels is None  # frames 3..5 have no .label file
    poses = ds.poses("00")
    assert poses.shape == (6, 4, 4)
    # KITTI ego moves forward roughly along the lidar x axis, ~1 m per frame in seq 00.
    step = np.linalg.norm(poses[1, :3, 3] - poses[0, :3, 3])
    assert 0.3 < step < 2.0


def test_semantic_and_instance_bits(real_kitti):
    raw = skio.read_labels(real_kitti / "sequences/00/labels/000000.label")
    sem, inst = skio.split_labels(raw)
    assert np.array_equal(skio.join_labels(sem, inst), raw)


def test_poses_use_inverse_tr_p_tr(tmp_path):
    rng = np.random.default_rng(0)
    tr = np.eye(4)
    tr[:3, :3] = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]])  # lidar -> camera axes, as in KITTI
    tr[:3, 3] = [0.1, -0.2, 0.3]
    lidar_poses = np.tile(np.eye(4), (3, 1, 1))
    lidar_poses[:, :3, 3] = rng.normal(size=(3, 3))
    skio.write_poses(tmp_path / "poses.txt", lidar_poses, tr)
    cam = skio.read_poses(tmp_path / "poses.txt")
    assert np.allclose(cam, tr @ lidar_poses @ np.linalg.inv(tr), atol=1e-8)
    back = skio.read_poses(tmp_path / "poses.txt", tr)
    assert np.allclose(back, lidar_poses, atol=1e-8)


def test_truncated_bin_names_file(tmp_path):
    seq = tmp_path / "sequences" / "00" / "velodyne"
    seq.mkdir(parents=True)
    (seq / "000000.bin").write_bytes(b"\0" * 20)
    ds = SemanticKittiDataset(str(tmp_path), ["00"])
    with pytest.raises(DataError, match=r"000000\.bin: size 20 bytes is not a multiple of 16"):
        ds.read("00", 0)


def test_label_count_mismatch_names_file(tiny_sequence):
    label = tiny_sequence / "sequences/00/labels/000001.label"
    skio.write_labels(label, np.zeros(10, np.uint32))
    ds = SemanticKittiDataset(str(tiny_sequence), ["00"])
    with pytest.raises(DataError, match=r"000001\.label: 10 labels but its scan has 2000 points"):
        ds.read("00", 1)


def test_missing_poses_names_file(tiny_sequence):
    (tiny_sequence / "sequences/00/poses.txt").unlink()
    ds = SemanticKittiDataset(str(tiny_sequence), ["00"])
    assert ds.read("00", 0).pose is None
    with pytest.raises(DataError, match=r"poses\.txt: poses file is missing; choose odometry=kiss_icp"):
        ds.poses("00")


def test_bad_pose_line_names_line(tiny_sequence):
    (tiny_sequence / "sequences/00/poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(DataError, match=r"poses\.txt:1: 11 numbers, expected 12"):
        SemanticKittiDataset(str(tiny_sequence), ["00"]).poses("00")


def test_non_finite_points_dropped_with_count(tiny_sequence, caplog):
    path = tiny_sequence / "sequences/00/velodyne/000000.bin"
    pts = skio.read_points(path)
    pts[[3, 7, 11], 0] = np.nan
    pts[5, 2] = np.inf
    pts.tofile(path)
    ds = SemanticKittiDataset(str(tiny_sequence), ["00"])
    with caplog.at_level(logging.WARNING):
        scan = ds.read("00", 0)
    assert "dropped 4 of 2000 points with non-finite values" in caplog.text
    assert len(scan) == 1996 and np.isfinite(scan.points).all()
    assert len(scan.labels) == 1996
    # predictions expand back to the file's rows, dropped rows unlabelled
    rows = scan.to_file_rows(np.zeros(len(scan), np.int64))
    assert len(rows) == 2000 and (rows[[3, 5, 7, 11]] == -1).all()


def test_empty_scan(tmp_path):
    seq = tmp_path / "sequences" / "00"
    skio.write_points(seq / "velodyne" / "000000.bin", np.zeros((0, 3), np.float32))
    skio.write_labels(seq / "labels" / "000000.label", np.zeros(0, np.uint32))
    scan = SemanticKittiDataset(str(tmp_path), ["00"]).read("00", 0)
    assert len(scan) == 0 and len(scan.labels) == 0


def test_missing_root_and_sequence(tmp_path):
    with pytest.raises(DataError, match="no 'sequences' folder"):
        SemanticKittiDataset(str(tmp_path), ["00"])
    (tmp_path / "sequences" / "00" / "velodyne").mkdir(parents=True)
    with pytest.raises(DataError, match=r"sequence '07'"):
        SemanticKittiDataset(str(tmp_path), ["07"])
