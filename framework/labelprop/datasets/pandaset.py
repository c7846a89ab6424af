"""PandaSet reader: the Pandar64 (P64) or the PandarGT (PFF) scans of a sequence, in the lidar pose's frame.

Layout (the dataset's own, read in place)::

    <root>/<seq>/lidar/NN.pkl.gz               gzip of a pickled pandas DataFrame, one row per point:
                                               x, y, z (world frame, m), i (0-255), t (s), d (0 P64, 1 PFF)
    <root>/<seq>/lidar/poses.json              one {position{x,y,z}, heading{w,x,y,z}} per frame:
                                               world <- Pandar64, the index is the frame number
    <root>/<seq>/annotations/semseg/NN.pkl.gz  DataFrame with one column ``class`` (ids 1..42), row-aligned
                                               with the lidar frame

Reading the pickles needs pandas (``pip install 'labelprop[pandaset]'``). Unpickling runs code from the
file: read only PandaSet files you trust.

Speed (docs/decisions.md, "Readers"): a frame's cost is the inflate of its ~8 MB of pickled arrays.
:meth:`PandaSetDataset.read` inflates the whole file in one call and unpickles from memory, takes the
columns as views and puts the points into the sensor frame with per-coordinate products (no BLAS);
:meth:`PandaSetDataset.read_reference` is the plain path (``pandas.read_pickle`` on the file, a
homogeneous matrix product) the tests hold it to.

Sensor frames (docs/decisions.md, "PandaSet"): ``poses.json`` is the only pose the data holds (world <-
lidar, the devkit's "ego" frame), and both sensors' scans are put into that frame: ``inv(pose) @ world``.
The Pandar64's points lie all around its origin, the PandarGT's in a cone about its +y (the front). The
calibration file's PandarGT extrinsic is not applied: composed with these poses (either direction) it puts
the PandarGT 0.1 m above the road and facing backwards, so its frames are not these poses' frames.
"""

from __future__ import annotations

import gzip
import io
import json
import logging
import zlib
from pathlib import Path
from typing import Any, Callable, Dict, List, Tuple

import numpy as np

from labelprop.datasets.base import Dataset
from labelprop.datasets.common import transform_columns
from labelprop.errors import ConfigError, DataError
from labelprop.labelsets import load_label_set
from labelprop.registry import register
from labelprop.types import Scan

log = logging.getLogger(__name__)

#: ``dataset.sensor`` value -> the ``d`` column's value of that sensor's rows.
SENSORS: Dict[str, int] = {"pandar64": 0, "pandar_gt": 1}


def pose_matrix(quaternions: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """``(F, 4, 4)`` float64 transforms from ``(F, 4)`` quaternions (w, x, y, z) and ``(F, 3)`` positions."""
    q = quaternions / np.linalg.norm(quaternions, axis=1, keepdims=True)
    w, x, y, z = q.T
    out = np.zeros((len(q), 4, 4), dtype=np.float64)
    out[:, 0] = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y), positions[:, 0]], 1)
    out[:, 1] = np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x), positions[:, 1]], 1)
    out[:, 2] = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y), positions[:, 2]], 1)
    out[:, 3, 3] = 1.0
    return out


def inflate_first_member(data: bytes) -> bytes:
    """The first member of the gzip file ``data``, inflated (CRC checked) into one buffer of the size
    the file's trailer states.

    A PandaSet file is one member, whose trailer is the file's last 8 bytes; sizing the output from
    it spares ``gzip.decompress`` its growing output blocks and their final join (a copy of the ~8 MB).
    The size is only a hint (a multi-member file's trailer is its last member's; a corrupt one is
    capped), and only the first member is read: for a pickle that is everything an unpickler reads
    whenever the pickle ends in it, and a pickle cut short by the member's end fails to unpickle.
    """
    hint = int.from_bytes(data[-4:], "little") if len(data) >= 18 else 0  # 18: header + trailer
    return zlib.decompress(data, 31, max(1, min(hint, 64 * len(data))))


def _pandas() -> Any:
    try:
        import pandas
    except ImportError:
        raise ConfigError("dataset=pandaset reads pickled pandas DataFrames and pandas is not installed; "
                          "run pip install 'labelprop[pandaset]'") from None
    return pandas


def read_poses_json(path: Path) -> np.ndarray:
    """``(F, 4, 4)`` float64 ``world <- lidar`` poses of a PandaSet ``poses.json``."""
    if not path.is_file():
        raise DataError(f"{path}: file is missing (PandaSet lidar poses)")
    try:
        entries = json.loads(path.read_text())
        quats = np.array([[e["heading"][k] for k in "wxyz"] for e in entries], dtype=np.float64).reshape(-1, 4)
        pos = np.array([[e["position"][k] for k in "xyz"] for e in entries], dtype=np.float64).reshape(-1, 3)
    except (ValueError, KeyError, TypeError) as err:
        raise DataError(f"{path}: not a PandaSet poses file (a list of {{position, heading}}): {err}") from None
    return pose_matrix(quats, pos)


@register("dataset", "pandaset")
class PandaSetDataset(Dataset):
    """One sensor of PandaSet sequences (``<root>/<seq>/lidar``, ``annotations/semseg``).

    Args:
        root: folder holding the sequence folders (``002/``, ...).
        sequences: sequence names (3 digits, e.g. ``["002"]``).
        sensor: ``pandar64`` (P64, the rotating 64-beam, ``d == 0``) or ``pandar_gt`` (PFF, the
            front-facing solid-state PandarGT, ``d == 1``).
        label_set: label-set name or YAML path the raw class ids (1..42) are mapped with.
        first_frame: first frame index (position in the sorted frame list) to read.
        num_frames: how many frames to read per sequence (-1: all).
    """

    def __init__(
        self,
        root: str,
        sequences: List[str] = ("002",),
        sensor: str = "pandar64",
        label_set: str = "pandaset",
        first_frame: int = 0,
        num_frames: int = -1,
    ) -> None:
        if sensor not in SENSORS:
            raise ConfigError(f"dataset.sensor={sensor!r}: choose one of {', '.join(SENSORS)}")
        self._pd = _pandas()
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise DataError(f"{root}: folder is missing; set dataset.root to a PandaSet folder (holding 002/, ...)")
        self._sequences = [f"{s:03d}" if isinstance(s, int) else str(s) for s in sequences]
        for seq in self._sequences:
            if not (self.root / seq / "lidar").is_dir():
                raise DataError(f"{self.root / seq / 'lidar'}: folder is missing (sequence {seq!r})")
        self.sensor = sensor
        self.sensor_id = SENSORS[sensor]
        try:
            self.label_set = load_label_set(label_set)
        except ValueError as err:
            raise ConfigError(f"dataset.label_set: {err}") from None
        self.first_frame = int(first_frame)
        self.num_frames = int(num_frames)
        self._frames: Dict[str, List[int]] = {}
        self._poses: Dict[str, np.ndarray] = {}

    def sequences(self) -> List[str]:
        return list(self._sequences)

    def frame_ids(self, sequence: str) -> List[int]:
        if sequence not in self._frames:
            names = [p.name[: -len(".pkl.gz")] for p in (self.root / sequence / "lidar").glob("*.pkl.gz")]
            ids = sorted(int(n) for n in names if n.isdigit())
            stop = None if self.num_frames < 0 else self.first_frame + self.num_frames
            self._frames[sequence] = ids[self.first_frame:stop]
        return self._frames[sequence]

    def _sensor_poses(self, sequence: str) -> np.ndarray:
        """Every entry of ``poses.json``: ``(F, 4, 4)`` world <- lidar, the frame of both sensors' scans."""
        if sequence not in self._poses:
            self._poses[sequence] = read_poses_json(self.root / sequence / "lidar" / "poses.json")
        return self._poses[sequence]

    def poses(self, sequence: str) -> np.ndarray:
        poses = self._sensor_poses(sequence)
        ids = self.frame_ids(sequence)
        if ids and max(ids) >= len(poses):
            raise DataError(f"{self.root / sequence / 'lidar' / 'poses.json'}: {len(poses)} poses but frame "
                            f"{max(ids):02d} exists")
        return poses[ids] if ids else poses[:0]

    def _decode(self, path: Path) -> Any:
        """The DataFrame of a ``.pkl.gz``: the file inflated in one call, then unpickled from memory."""
        data = path.read_bytes()
        try:
            return self._pd.read_pickle(io.BytesIO(inflate_first_member(data)), compression=None)
        except Exception:  # a pickle spanning gzip members, or a broken file: the whole-file decode decides
            return self._pd.read_pickle(io.BytesIO(gzip.decompress(data)), compression=None)

    def _frame(self, path: Path, columns: Tuple[str, ...], decode: Callable[[Path], Any]) -> Dict[str, np.ndarray]:
        """``columns`` of the DataFrame pickled in ``path`` as numpy arrays (views, no copies)."""
        if not path.is_file():
            raise DataError(f"{path}: file is missing")
        try:
            frame = decode(path)
        except Exception as err:  # a broken gzip or pickle: name the file, not pandas' internals
            raise DataError(f"{path}: not a readable pickled DataFrame ({type(err).__name__}: {err})") from None
        missing = [c for c in columns if c not in getattr(frame, "columns", ())]
        if missing:
            raise DataError(f"{path}: DataFrame has no column(s) {missing}")
        return {c: frame[c].to_numpy() for c in columns}

    def read(self, sequence: str, frame: int) -> Scan:
        return self._read(sequence, frame, reference=False)

    def read_reference(self, sequence: str, frame: int) -> Scan:
        """:meth:`read` the plain way: ``pandas.read_pickle`` on the file, the points through the
        homogeneous ``inv(pose)``; the same scan up to float rounding (the tests hold the fast path to it)."""
        return self._read(sequence, frame, reference=True)

    def _read(self, sequence: str, frame: int, reference: bool) -> Scan:
        decode = self._pd.read_pickle if reference else self._decode
        seq_dir = self.root / sequence
        lidar_path = seq_dir / "lidar" / f"{frame:02d}.pkl.gz"
        lidar = self._frame(lidar_path, ("x", "y", "z", "i", "t", "d"), decode)
        n_file = len(lidar["d"])
        rows = np.flatnonzero(lidar["d"] == self.sensor_id)
        intensity = lidar["i"][rows].astype(np.float32)
        times = lidar["t"][rows].astype(np.float64, copy=False)

        raw = None
        label_path = seq_dir / "annotations" / "semseg" / f"{frame:02d}.pkl.gz"
        if label_path.exists():
            classes = self._frame(label_path, ("class",), decode)["class"]
            if len(classes) != n_file:
                raise DataError(f"{label_path}: {len(classes)} labels but {lidar_path.name} has {n_file} points")
            raw = classes[rows].astype(np.int64, copy=False).astype(np.uint32)  # stored as int64 or str: both parse

        poses = self._sensor_poses(sequence)
        if frame >= len(poses):
            raise DataError(f"{seq_dir / 'lidar' / 'poses.json'}: {len(poses)} poses but frame {frame:02d} exists")
        pose = poses[frame]
        world = [lidar[c][rows].astype(np.float64, copy=False) for c in "xyz"]
        if reference:
            homogeneous = np.stack(world + [np.ones(len(rows))], axis=1)
            points = (homogeneous @ np.linalg.inv(pose).T)[:, :3].astype(np.float32)
        else:  # inv(pose) as per-coordinate products written into the float32 scan (no (N, 3) matmul)
            points = np.empty((len(rows), 3), dtype=np.float32)
            for axis, column in enumerate(transform_columns(np.linalg.inv(pose), *world)):
                points[:, axis] = column

        finite = np.isfinite(points).all(axis=1)
        if not finite.all():
            log.warning("%s: dropped %d of %d points with non-finite values", lidar_path, (~finite).sum(), len(rows))
            rows, points, intensity, times = rows[finite], points[finite], intensity[finite], times[finite]
            raw = None if raw is None else raw[finite]
        return Scan(
            points=points, intensity=intensity,
            timestamps=times - times.min() if len(times) else times,
            labels=None if raw is None else self.label_set.to_train(raw), pose=pose,
            sequence=sequence, frame=frame, raw_labels=raw, file_index=rows.astype(np.int64), file_points=n_file,
        )
