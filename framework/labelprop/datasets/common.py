"""Helpers shared by the dataset readers: optional extras, poses, frame windows, count checks."""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType
from typing import List, Sequence, Tuple

import numpy as np

from labelprop.errors import ConfigError, DataError


def require_extra(module: str, extra: str, dataset: str) -> ModuleType:
    """Import ``module`` or raise a ConfigError naming the ``labelprop[extra]`` that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ConfigError(
            f"dataset={dataset} needs the Python package {module.split('.')[0]!r}: "
            f"pip install 'labelprop[{extra}]'"
        ) from None


def quaternion_matrix(wxyz: Sequence[float]) -> np.ndarray:
    """``(3, 3)`` float64 rotation of a unit quaternion given w first (normalised here)."""
    w, x, y, z = np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(np.asarray(wxyz, dtype=np.float64))
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rigid(rotation: np.ndarray, translation: Sequence[float]) -> np.ndarray:
    """``(4, 4)`` float64 homogeneous transform from a ``(3, 3)`` rotation and a translation."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = np.asarray(translation, dtype=np.float64)
    return out


def transform_columns(matrix: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
                      dtype: type = np.float64) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``matrix[:3, :3] @ p + matrix[:3, 3]`` for points given as three ``(N,)`` coordinate arrays.

    Contiguous per-coordinate products instead of an ``(N, 3) @ (3, 3)`` matmul: with a threaded BLAS
    on a busy machine the matmul costs tens of milliseconds for a scan, the broadcast ``(N, 1) * (3,)``
    form nearly as much. ``dtype`` is the matrix entries' type: ``np.float32`` keeps float32 columns in
    float32 (a float64 entry promotes them to float64).
    """
    m = np.asarray(matrix, dtype=dtype)
    out = []
    for i in range(3):  # m0 x + m1 y + m2 z + m3, summed in place (the same roundings, fewer fresh arrays)
        row = m[i, 0] * x
        row += m[i, 1] * y
        row += m[i, 2] * z
        row += m[i, 3]
        out.append(row)
    return tuple(out)  # type: ignore[return-value]


def frame_window(ids: List, first_frame: int, num_frames: int) -> List:
    """``ids[first_frame : first_frame + num_frames]`` (``num_frames < 0``: to the end)."""
    stop = None if num_frames < 0 else first_frame + num_frames
    return list(ids[first_frame:stop])


def check_count(path: Path, what: str, count: int, num_points: int) -> None:
    """DataError when a per-point file holds ``count`` entries for a scan of ``num_points``."""
    if count != num_points:
        raise DataError(f"{path}: {count} {what} but its scan has {num_points} points")


def read_array(path: Path, dtype: np.dtype, columns: int, what: str) -> np.ndarray:
    """``(N, columns)`` (or ``(N,)`` for 1) array of ``dtype`` from a raw binary file; DataError when
    the file is missing or its size is not a whole number of rows."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as err:
        raise DataError(f"{path}: cannot read {what} ({err.strerror})") from None
    row = np.dtype(dtype).itemsize * columns
    if size % row:
        raise DataError(f"{path}: size {size} bytes is not a multiple of {row} ({what}, {columns} x {np.dtype(dtype)})")
    data = np.fromfile(path, dtype=dtype)
    return data if columns == 1 else data.reshape(-1, columns)
