"""Dependency-free pictures of point clouds: PNG writer, bird's-eye and range-image rasterisers, PLY writer.

Colours are ``(N, 3)`` uint8 per point; :func:`colorize` turns class ids into
colours with a ``(C, 3)`` palette (e.g. ``LabelSet.colors``).
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Optional, Sequence, Tuple, Union

import numpy as np

PathLike = Union[str, Path]


def write_png(path: PathLike, rgb: np.ndarray) -> None:
    """Write an ``(H, W, 3)`` (or ``(H, W)`` grey) uint8 image as an 8-bit PNG."""
    img = np.asarray(rgb)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {img.shape}")
    img = np.ascontiguousarray(img, dtype=np.uint8)
    h, w, _ = img.shape
    # Filter type 0 (None) on every scanline: a zero byte in front of each row.
    raw = np.concatenate([np.zeros((h, 1), np.uint8), img.reshape(h, w * 3)], axis=1).tobytes()

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_bytes(png)


def read_png(path: PathLike) -> np.ndarray:
    """Read back a PNG written by :func:`write_png` (8-bit RGB, filter 0 only): ``(H, W, 3)`` uint8."""
    data = Path(path).read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG file")
    pos, idat, w, h = 8, b"", 0, 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        tag, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if tag == b"IHDR":
            w, h = struct.unpack(">II", body[:8])
        elif tag == b"IDAT":
            idat += body
        pos += 12 + n
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + w * 3)
    if rows[:, 0].any():
        raise ValueError(f"{path}: only filter type 0 is supported")
    return rows[:, 1:].reshape(h, w, 3).copy()


def colorize(ids: np.ndarray, palette: np.ndarray, unknown: Sequence[int] = (0, 0, 0)) -> np.ndarray:
    """``(N, 3)`` uint8 colours of class ids ``(N,)`` from a ``(C, 3)`` palette.

    Ids outside ``0..C-1`` (e.g. -1, ignored) get ``unknown``.
    """
    ids = np.asarray(ids, np.int64)
    pal = np.concatenate([np.asarray(palette, np.uint8).reshape(-1, 3), np.asarray(unknown, np.uint8)[None]])
    return pal[np.where((ids >= 0) & (ids < len(pal) - 1), ids, len(pal) - 1)]


def bev_image(points: np.ndarray, colors: np.ndarray, extent: Tuple[float, float, float, float] = (-50, 50, -50, 50),
              resolution: float = 0.1, background: Sequence[int] = (0, 0, 0)) -> np.ndarray:
    """Bird's-eye view: ``(H, W, 3)`` uint8, +x up the image, +y to the left; the highest point wins a pixel.

    Args:
        points: ``(N, 3)`` xyz.
        colors: ``(N, 3)`` uint8.
        extent: ``(xmin, xmax, ymin, ymax)`` metres.
        resolution: metres per pixel.
    """
    xmin, xmax, ymin, ymax = extent
    h = int(np.ceil((xmax - xmin) / resolution))
    w = int(np.ceil((ymax - ymin) / resolution))
    img = np.empty((h, w, 3), np.uint8)
    img[:] = np.asarray(background, np.uint8)
    pts = np.asarray(points, np.float64)
    if len(pts) == 0:
        return img
    row = np.floor((xmax - pts[:, 0]) / resolution).astype(np.int64)
    col = np.floor((ymax - pts[:, 1]) / resolution).astype(np.int64)
    ok = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    # Draw in increasing height: numpy fancy assignment keeps the last write per pixel.
    order = np.flatnonzero(ok)[np.argsort(pts[ok, 2], kind="stable")]
    img[row[order], col[order]] = np.asarray(colors, np.uint8)[order]
    return img


def range_image(points: np.ndarray, colors: np.ndarray, width: int = 1024, height: int = 64,
                fov_up: float = 3.0, fov_down: float = -25.0, h_fov: Optional[Tuple[float, float]] = None,
                rows: Optional[np.ndarray] = None, background: Sequence[int] = (0, 0, 0)) -> np.ndarray:
    """Spherical projection: ``(height, width, 3)`` uint8; the nearest point wins a pixel.

    Columns span azimuth ``h_fov = (left_deg, right_deg)`` (default: +180 to -180, i.e. the
    back, left, front, right, back); rows span elevation ``fov_up`` (top) to ``fov_down``
    degrees, or are given directly by ``rows`` (e.g. the ring index of each point).
    """
    img = np.empty((height, width, 3), np.uint8)
    img[:] = np.asarray(background, np.uint8)
    pts = np.asarray(points, np.float64)
    if len(pts) == 0:
        return img
    left, right = (180.0, -180.0) if h_fov is None else h_fov
    dist = np.linalg.norm(pts, axis=1)
    az = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
    col = np.floor((left - az) / (left - right) * width).astype(np.int64)
    if rows is None:
        el = np.degrees(np.arcsin(np.clip(pts[:, 2] / np.maximum(dist, 1e-9), -1, 1)))
        row = np.floor((fov_up - el) / (fov_up - fov_down) * height).astype(np.int64)
    else:
        row = np.asarray(rows, np.int64)
    ok = (row >= 0) & (row < height) & (col >= 0) & (col < width)
    order = np.flatnonzero(ok)[np.argsort(-dist[ok], kind="stable")]  # far first, near overwrites
    img[row[order], col[order]] = np.asarray(colors, np.uint8)[order]
    return img


def stack_images(images: Sequence[np.ndarray], gap: int = 4, background: Sequence[int] = (255, 255, 255)) -> np.ndarray:
    """Stack images vertically (left-aligned, padded to the widest) with ``gap`` pixel separators."""
    w = max(im.shape[1] for im in images)
    parts = []
    for i, im in enumerate(images):
        pad = np.empty((im.shape[0], w, 3), np.uint8)
        pad[:] = np.asarray(background, np.uint8)
        pad[:, :im.shape[1]] = im
        parts.append(pad)
        if i < len(images) - 1 and gap:
            sep = np.empty((gap, w, 3), np.uint8)
            sep[:] = np.asarray(background, np.uint8)
            parts.append(sep)
    return np.concatenate(parts, axis=0)


def write_ply(path: PathLike, points: np.ndarray, colors: Optional[np.ndarray] = None, binary: bool = True) -> None:
    """Write ``(N, 3)`` points with optional ``(N, 3)`` uint8 colours as a PLY file (binary little-endian or ASCII)."""
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    n = len(pts)
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", f"element vertex {n}",
              "property float x", "property float y", "property float z"]
    if colors is not None:
        colors = np.asarray(colors, np.uint8).reshape(-1, 3)
        if len(colors) != n:
            raise ValueError(f"{len(colors)} colours for {n} points")
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    head = ("\n".join(header + ["end_header"]) + "\n").encode()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if binary:
        fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")] + ([("r", "u1"), ("g", "u1"), ("b", "u1")]
                                                             if colors is not None else [])
        rec = np.empty(n, dtype=fields)
        rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
        if colors is not None:
            rec["r"], rec["g"], rec["b"] = colors[:, 0], colors[:, 1], colors[:, 2]
        Path(path).write_bytes(head + rec.tobytes())
    else:
        cols = [pts[:, i].astype(np.float64) for i in range(3)]
        fmt = "%.6g %.6g %.6g"
        if colors is not None:
            cols += [colors[:, i] for i in range(3)]
            fmt += " %d %d %d"
        body = "".join(fmt % row + "\n" for row in zip(*cols)) if n else ""
        Path(path).write_bytes(head + body.encode())


def read_ply(path: PathLike) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """Read a PLY written by :func:`write_ply`: ``(N, 3)`` float32 points and ``(N, 3)`` uint8 colours or None."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().splitlines()
    n = int(next(h for h in header if h.startswith("element vertex")).split()[-1])
    has_color = any("red" in h for h in header)
    if "binary_little_endian" in header[1]:
        fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")] + ([("r", "u1"), ("g", "u1"), ("b", "u1")]
                                                             if has_color else [])
        rec = np.frombuffer(data[end:], dtype=fields, count=n)
        pts = np.stack([rec["x"], rec["y"], rec["z"]], axis=1)
        cols = np.stack([rec["r"], rec["g"], rec["b"]], axis=1) if has_color else None
        return pts.astype(np.float32), cols
    table = np.loadtxt(data[end:].decode().splitlines(), ndmin=2) if n else np.zeros((0, 6 if has_color else 3))
    return table[:, :3].astype(np.float32), (table[:, 3:6].astype(np.uint8) if has_color else None)
