"""Waymo Open Dataset v2 reader: parquet components read with pyarrow, range images -> points in numpy.

Layout: ``<root>/<component>/<segment context name>.parquet``. Components read (docs/datasets.md):
``lidar`` (range images), ``lidar_calibration`` (beam inclinations, extrinsic), ``vehicle_pose`` (the frame's
``world <- vehicle``), ``lidar_segmentation`` (labels, where present). Column names follow the v2 schema:
``key.<field>`` for keys, ``[<Component>].<field>`` for values.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from labelprop.datasets.base import Dataset
from labelprop.datasets.common import frame_window, require_extra, transform_columns
from labelprop.errors import ConfigError, DataError
from labelprop.labelsets import load_label_set
from labelprop.registry import register
from labelprop.types import Scan

log = logging.getLogger(__name__)

LASERS = {"TOP": 1, "FRONT": 2, "SIDE_LEFT": 3, "SIDE_RIGHT": 4, "REAR": 5}
KEY_SEGMENT = "key.segment_context_name"
KEY_TIME = "key.frame_timestamp_micros"
KEY_LASER = "key.laser_name"
LIDAR = "[LiDARComponent].range_image_return{}"
CALIB = "[LiDARCalibrationComponent]"
SEG = "[LiDARSegmentationLabelComponent].range_image_return{}"
POSE = "[VehiclePoseComponent].world_from_vehicle.transform"
PIXEL_POSE = "[LiDARPoseComponent].range_image_return{}"


def beam_inclinations(height: int, values: Optional[Sequence[float]], low: float, high: float) -> np.ndarray:
    """``(H,)`` float64 inclination (rad) of each range-image row; row 0 is the top beam.

    ``values`` (ascending, as calibrated) when given, else ``H`` rows spread uniformly over
    ``[low, high]`` at their centres.
    """
    if values is not None and len(values):
        incl = np.asarray(values, dtype=np.float64)
        if len(incl) != height:
            raise DataError(f"lidar_calibration: {len(incl)} beam inclinations for a range image of {height} rows")
    else:
        incl = low + (np.arange(height) + 0.5) / height * (high - low)
    return incl[::-1].copy()


def pixel_rays(height: int, width: int, inclination: np.ndarray, extrinsic: np.ndarray) -> np.ndarray:
    """``(H * W, 3)`` float32 unit ray of each range-image pixel (row major) in the lidar frame.

    Args:
        height, width: the range image's size.
        inclination: ``(H,)`` float64 row inclinations (row 0 on top).
        extrinsic: ``(4, 4)`` float64 ``vehicle <- lidar``; the columns are indexed by the vehicle-frame
            azimuth (column 0 looking backwards, then clockwise seen from above), so the lidar's yaw
            in the vehicle is taken off.
    """
    yaw = np.arctan2(extrinsic[1, 0], extrinsic[0, 0])
    azimuth = ((width - np.arange(width) - 0.5) / width * 2.0 - 1.0) * np.pi - yaw
    cos_incl = np.cos(inclination).astype(np.float32)[:, None]
    rays = np.empty((height, width, 3), dtype=np.float32)
    rays[..., 0] = cos_incl * np.cos(azimuth).astype(np.float32)
    rays[..., 1] = cos_incl * np.sin(azimuth).astype(np.float32)
    rays[..., 2] = np.sin(inclination).astype(np.float32)[:, None]
    return rays.reshape(-1, 3)


def range_images_to_points(images: Sequence[np.ndarray], rays: np.ndarray
                           ) -> Tuple[np.ndarray, List[np.ndarray]]:
    """Lidar-frame points of one lidar's range images (its returns), concatenated in the given order.

    Args:
        images: ``(H, W, C)`` float32 images of one shape, channel 0 the range (m); pixels with
            range <= 0 hold no return.
        rays: ``(H * W, 3)`` float32 from :func:`pixel_rays`.

    Returns:
        ``(N, 3)`` float32 points, and per image the ``(N_r,)`` int64 flat pixel index (row major) of
        its points, in the points' order (``sum N_r = N``).
    """
    ranges = [image[..., 0].reshape(-1) for image in images]
    pixels = [np.flatnonzero(r > 0) for r in ranges]
    valid = np.concatenate([r[p] for r, p in zip(ranges, pixels)])
    # one gather over every return (np.take: rows gathered ~4x faster than rays[pixel])
    return np.take(rays, np.concatenate(pixels), axis=0) * valid[:, None], pixels


def deskew(points: np.ndarray, pixel_pose: np.ndarray, extrinsic: np.ndarray, world_from_vehicle: np.ndarray
           ) -> np.ndarray:
    """Move each point from the vehicle pose at its own capture time to the frame's pose.

    Args:
        points: ``(N, 3)`` float32 lidar-frame points as measured.
        pixel_pose: ``(N, 6)`` per-point ``roll, pitch, yaw, x, y, z`` (``world <- vehicle`` at the
            point's time; rotation ``Rz(yaw) Ry(pitch) Rx(roll)``).
        extrinsic: ``(4, 4)`` ``vehicle <- lidar``.
        world_from_vehicle: ``(4, 4)`` the frame's vehicle pose.

    Returns:
        ``(N, 3)`` float32 points in the lidar frame at the frame's pose.

    The same transform as :func:`deskew_reference`, as float32 per-coordinate products (three plane
    rotations, no per-point matrices). World positions reach kilometres, where float32 steps are
    millimetres, so each point's shift is taken relative to the frame's vehicle position in float64
    before the float32 arithmetic: what is left is metres to a lidar's 75 m of range, where float32
    rounds to a few micrometres per operation.
    """
    f32 = np.float32
    cols = np.ascontiguousarray(np.asarray(points).T, dtype=f32)
    x, y, z = transform_columns(extrinsic, cols[0], cols[1], cols[2], dtype=f32)
    roll, pitch, yaw = np.ascontiguousarray(np.asarray(pixel_pose)[:, :3].T, dtype=f32)
    y, z = _rotate_plane(y, z, roll)  # Rx(roll), then Ry(pitch) (z towards x), then Rz(yaw)
    z, x = _rotate_plane(z, x, pitch)
    x, y = _rotate_plane(x, y, yaw)
    origin = world_from_vehicle[:3, 3]
    for column, k in ((x, 0), (y, 1), (z, 2)):
        column += (np.asarray(pixel_pose[:, 3 + k], dtype=np.float64) - origin[k]).astype(f32)
    rotation_only = world_from_vehicle.copy()
    rotation_only[:3, 3] = 0.0  # its translation went into the shifts
    back = np.linalg.inv(rotation_only @ extrinsic)
    out = np.empty((len(cols[0]), 3), dtype=f32)
    for axis, column in enumerate(transform_columns(back, x, y, z, dtype=f32)):
        out[:, axis] = column
    return out


def _rotate_plane(a: np.ndarray, b: np.ndarray, angle: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """``(cos a - sin b, sin a + cos b)`` per element: the rotation by ``angle`` of the (a, b) plane."""
    cos, sin = np.cos(angle), np.sin(angle)
    new_a = cos * a
    new_a -= sin * b
    new_b = sin * a
    new_b += cos * b
    return new_a, new_b


def deskew_reference(points: np.ndarray, pixel_pose: np.ndarray, extrinsic: np.ndarray,
                     world_from_vehicle: np.ndarray) -> np.ndarray:
    """:func:`deskew` the plain way, in float64: each point's ``world <- vehicle`` as a 4 x 4 matrix,
    then ``inv(world_from_vehicle @ extrinsic) @ pose_i @ extrinsic @ p``; ``(N, 3)`` float32."""
    roll, pitch, yaw = np.asarray(pixel_pose[:, :3], dtype=np.float64).T
    n = len(roll)
    one, zero = np.ones(n), np.zeros(n)
    c, s = np.cos, np.sin
    rx = np.stack([one, zero, zero, zero, c(roll), -s(roll), zero, s(roll), c(roll)], 1).reshape(n, 3, 3)
    ry = np.stack([c(pitch), zero, s(pitch), zero, one, zero, -s(pitch), zero, c(pitch)], 1).reshape(n, 3, 3)
    rz = np.stack([c(yaw), -s(yaw), zero, s(yaw), c(yaw), zero, zero, zero, one], 1).reshape(n, 3, 3)
    pose = np.zeros((n, 4, 4))
    pose[:, :3, :3] = rz @ ry @ rx
    pose[:, :3, 3] = pixel_pose[:, 3:]
    pose[:, 3, 3] = 1.0
    chain = np.linalg.inv(world_from_vehicle @ extrinsic) @ pose @ extrinsic  # (N, 4, 4): lidar(frame) <- lidar(t_i)
    homogeneous = np.c_[np.asarray(points, dtype=np.float64), one]
    return np.einsum("nij,nj->ni", chain, homogeneous)[:, :3].astype(np.float32)


@register("dataset", "waymo")
class WaymoDataset(Dataset):
    """Waymo v2 segments: one lidar's range images per frame, in time order (10 Hz).

    Points are in the lidar frame, ring = range-image row (0 = top beam), intensity = channel 1. Labels
    exist on the TOP lidar only, on some frames (others run unscored). Sensor poses are
    ``world <- vehicle`` x the calibration's ``vehicle <- lidar``.

    Args:
        root: folder holding the component folders (``lidar/``, ``lidar_calibration/``, ...).
        segments: segment context names to read; null: every ``lidar/*.parquet``, sorted.
        laser: ``TOP``, ``FRONT``, ``SIDE_LEFT``, ``SIDE_RIGHT`` or ``REAR``.
        returns: range-image returns to read (1, 2 or both), concatenated in that order.
        label_set: label-set name or YAML path the segmentation classes are mapped with.
        deskew: with the TOP lidar, the ``lidar_pose`` and ``vehicle_pose`` components present, move each
            point to the frame's pose (the per-pixel poses undo the motion during the sweep).
        first_frame: first frame (position in the segment's time order) to read.
        num_frames: frames per segment (-1: all).
    """

    def __init__(
        self,
        root: str,
        segments: Optional[List[str]] = None,
        laser: str = "TOP",
        returns: List[int] = (1,),
        label_set: str = "waymo",
        deskew: bool = True,
        first_frame: int = 0,
        num_frames: int = -1,
    ) -> None:
        self.deskew = bool(deskew)
        self._pq = require_extra("pyarrow.parquet", "waymo", "waymo")
        if laser not in LASERS:
            raise ConfigError(f"dataset.laser={laser!r}: unknown lidar; one of {', '.join(LASERS)}")
        self.laser, self.laser_id = laser, LASERS[laser]
        self.returns = [int(r) for r in returns]
        if not self.returns or any(r not in (1, 2) for r in self.returns):
            raise ConfigError(f"dataset.returns={list(returns)}: a list of 1 and/or 2")
        self.root = Path(root).expanduser()
        if not (self.root / "lidar").is_dir():
            raise DataError(f"{self.root / 'lidar'}: folder is missing; set dataset.root to the folder of the v2 "
                            "component folders (lidar/, lidar_calibration/, vehicle_pose/, ...)")
        names = sorted(p.stem for p in (self.root / "lidar").glob("*.parquet")) if segments is None else list(segments)
        for name in names:
            for component in ("lidar", "lidar_calibration"):
                if not self._path(component, name).is_file():
                    raise DataError(f"{self._path(component, name)}: component file is missing (segment {name!r})")
        self._segments = names
        self.label_set = load_label_set(label_set)
        self.first_frame, self.num_frames = int(first_frame), int(num_frames)
        self._times: Dict[str, List[int]] = {}
        self._calib: Dict[str, Tuple[np.ndarray, Optional[Sequence[float]], float, float]] = {}
        self._poses: Dict[str, Optional[np.ndarray]] = {}
        self._row_index: Dict[Tuple[str, str], Dict[int, Tuple[int, int]]] = {}
        self._group: Dict[str, Tuple[Tuple[str, int], object]] = {}
        self._rays: Dict[Tuple[str, int, int], np.ndarray] = {}

    def _path(self, component: str, segment: str) -> Path:
        return self.root / component / f"{segment}.parquet"

    def _read(self, component: str, segment: str, columns: List[str], filters: Optional[list] = None):
        path = self._path(component, segment)
        try:
            return self._pq.read_table(path, columns=columns, filters=filters)
        except FileNotFoundError:
            raise DataError(f"{path}: component file is missing (segment {segment!r})") from None
        except (KeyError, ValueError, OSError) as err:  # missing column, bad file
            raise DataError(f"{path}: cannot read columns {columns}: {err}") from None

    def _rows(self, component: str, segment: str) -> Dict[int, Tuple[int, int]]:
        """frame time (us) -> (row group, row in it) of this lidar's rows of a component file."""
        key = (component, segment)
        if key not in self._row_index:
            path = self._path(component, segment)
            try:
                handle = self._pq.ParquetFile(path)
                index: Dict[int, Tuple[int, int]] = {}
                for group in range(handle.num_row_groups):
                    keys = handle.read_row_group(group, columns=[KEY_TIME, KEY_LASER])
                    times = keys.column(KEY_TIME).to_numpy()
                    for row in np.flatnonzero(keys.column(KEY_LASER).to_numpy() == self.laser_id):
                        index[int(times[row])] = (group, int(row))
            except FileNotFoundError:
                raise DataError(f"{path}: component file is missing (segment {segment!r})") from None
            except (KeyError, ValueError, OSError) as err:
                raise DataError(f"{path}: cannot read columns {[KEY_TIME, KEY_LASER]}: {err}") from None
            self._row_index[key] = index
        return self._row_index[key]

    def sequences(self) -> List[str]:
        return list(self._segments)

    def _frame_times(self, segment: str) -> List[int]:
        if segment not in self._times:
            times = sorted(self._rows("lidar", segment))
            if not times:
                raise DataError(f"{self._path('lidar', segment)}: no rows of laser {self.laser} ({self.laser_id})")
            self._times[segment] = frame_window(times, self.first_frame, self.num_frames)
        return self._times[segment]

    def frame_ids(self, sequence: str) -> List[int]:
        return list(range(len(self._frame_times(sequence))))

    def _calibration(self, segment: str) -> Tuple[np.ndarray, Optional[Sequence[float]], float, float]:
        if segment not in self._calib:
            cols = [f"{CALIB}.extrinsic.transform", f"{CALIB}.beam_inclination.min", f"{CALIB}.beam_inclination.max"]
            path = self._path("lidar_calibration", segment)
            names = self._pq.read_schema(path).names if path.is_file() else []
            has_values = f"{CALIB}.beam_inclination.values" in names
            table = self._read("lidar_calibration", segment, cols + ([f"{CALIB}.beam_inclination.values"] if has_values
                                                                   else []), [(KEY_LASER, "==", self.laser_id)])
            if table.num_rows != 1:
                raise DataError(f"{path}: {table.num_rows} calibration rows for laser {self.laser}, expected 1")
            row = {c: table.column(c)[0].as_py() for c in table.column_names}
            extrinsic = np.asarray(row[cols[0]], dtype=np.float64).reshape(4, 4)
            values = row.get(f"{CALIB}.beam_inclination.values")
            self._calib[segment] = (extrinsic, values, float(row[cols[1]]), float(row[cols[2]]))
        return self._calib[segment]

    def _vehicle_poses(self, segment: str) -> Optional[np.ndarray]:
        if segment not in self._poses:
            if not self._path("vehicle_pose", segment).is_file():
                self._poses[segment] = None
            else:
                table = self._read("vehicle_pose", segment, [KEY_TIME, POSE])
                by_time = dict(zip(table.column(KEY_TIME).to_pylist(), table.column(POSE).to_pylist()))
                times = self._frame_times(segment)
                missing = [t for t in times if t not in by_time]
                if missing:
                    raise DataError(f"{self._path('vehicle_pose', segment)}: no pose for frame time(s) {missing[:3]} us")
                extrinsic = self._calibration(segment)[0]
                world = np.asarray([by_time[t] for t in times], dtype=np.float64).reshape(-1, 4, 4)
                self._poses[segment] = world @ extrinsic
        return self._poses[segment]

    def poses(self, sequence: str) -> np.ndarray:
        poses = self._vehicle_poses(sequence)
        if poses is None:
            raise DataError(f"{self._path('vehicle_pose', sequence)}: component file is missing; "
                            "use odometry=kiss_icp or add the vehicle_pose component")
        return poses.copy()

    def _image(self, component: str, column: str, ret: int, segment: str, time: int, channels: int,
               dtype, returns: Optional[List[int]] = None) -> Optional[np.ndarray]:
        """The ``(H, W, channels)`` image of return ``ret`` at ``time``; None when the file has no such row.

        Reads whole row groups (every selected return at once) and keeps the last one per component,
        so a sequence read in time order decodes each row group once.
        """
        where = self._rows(component, segment).get(time)
        if where is None:
            return None
        group, row = where
        cached = self._group.get(component)
        if cached is None or cached[0] != (segment, group):
            columns = [f"{column.format(r)}.{f}" for r in (returns or self.returns) for f in ("values", "shape")]
            try:
                table = self._pq.ParquetFile(self._path(component, segment)).read_row_group(group, columns=columns)
            except (KeyError, ValueError, OSError) as err:
                raise DataError(f"{self._path(component, segment)}: cannot read columns {columns}: {err}") from None
            cached = self._group[component] = ((segment, group), table)
        table = cached[1]
        name = column.format(ret)
        shape = table.column(f"{name}.shape")[row].values.to_numpy()
        values = table.column(f"{name}.values")[row].values.to_numpy(zero_copy_only=False)
        if len(shape) != 3 or shape[2] != channels or values.size != int(np.prod(shape)):
            raise DataError(f"{self._path(component, segment)}: {name} at {time} us: {values.size} values for "
                            f"shape {shape.tolist()} (expected H x W x {channels})")
        return values.astype(dtype, copy=False).reshape(shape)

    def read(self, sequence: str, frame: int) -> Scan:
        time = self._frame_times(sequence)[frame]
        extrinsic, values, low, high = self._calibration(sequence)
        has_seg = self.laser == "TOP" and self._path("lidar_segmentation", sequence).is_file()
        poses = self._vehicle_poses(sequence)
        pixel_pose = None
        if self.deskew and self.laser == "TOP" and poses is not None and self._path("lidar_pose", sequence).is_file():
            # TOP only, return 1 only: the second return was measured at the same instants
            pixel_pose = self._image("lidar_pose", PIXEL_POSE, 1, sequence, time, 6, np.float32, returns=[1])
        images = []
        for ret in self.returns:
            image = self._image("lidar", LIDAR, ret, sequence, time, 4, np.float32)
            if image is None:
                raise DataError(f"{self._path('lidar', sequence)}: no range image for laser {self.laser} at {time} us")
            if images and image.shape != images[0].shape:
                raise DataError(f"{self._path('lidar', sequence)}: return {ret} at {time} us is {list(image.shape)}, "
                                f"return {self.returns[0]} {list(images[0].shape)}")
            images.append(image)
        height, width = images[0].shape[:2]
        rays = self._rays.get((sequence, height, width))
        if rays is None:
            incl = beam_inclinations(height, values, low, high)
            rays = self._rays[(sequence, height, width)] = pixel_rays(height, width, incl, extrinsic)
        points, pixels = range_images_to_points(images, rays)
        pixel = np.concatenate(pixels)  # every return's points, return by return
        if pixel_pose is not None:
            if pixel_pose.shape[:2] != (height, width):
                raise DataError(f"{self._path('lidar_pose', sequence)}: pose image {list(pixel_pose.shape[:2])} "
                                f"at {time} us does not match the range image {[height, width]}")
            world_from_vehicle = poses[frame] @ np.linalg.inv(extrinsic)
            points = deskew(points, np.take(pixel_pose.reshape(-1, 6), pixel, axis=0), extrinsic, world_from_vehicle)
        intensity = np.concatenate([image[..., 1].reshape(-1)[p] for image, p in zip(images, pixels)])
        raw_labels = None
        if has_seg:
            segs = [self._image("lidar_segmentation", SEG, ret, sequence, time, 2, np.int32) for ret in self.returns]
            for seg in segs:
                if seg is not None and seg.shape[:2] != (height, width):
                    raise DataError(f"{self._path('lidar_segmentation', sequence)}: label image "
                                    f"{list(seg.shape[:2])} at {time} us does not match the range image "
                                    f"{[height, width]}")
            if all(seg is not None for seg in segs):
                flat = np.concatenate([np.take(seg.reshape(-1, 2), p, axis=0) for seg, p in zip(segs, pixels)])
                raw_labels = flat[:, 1].astype(np.uint32) | (flat[:, 0].astype(np.uint32) << 16)
        return Scan(
            points=points, intensity=intensity.astype(np.float32, copy=False),
            labels=None if raw_labels is None else self.label_set.to_train(raw_labels & 0xFFFF),
            pose=None if poses is None else poses[frame].copy(), sequence=sequence, frame=frame,
            raw_labels=raw_labels, ring=pixel // width,
        )
