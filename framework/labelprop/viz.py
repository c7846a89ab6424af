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

from labelprop.io import atomic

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
    atomic.write_bytes(path, png)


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


# A 5 x 7 pixel font for chart labels (upper case, digits, a few signs); read-only.
_GLYPHS = {
    "0": ["01110", "10001", "10011", "10101", "11001", "10001", "01110"],
    "1": ["00100", "01100", "00100", "00100", "00100", "00100", "01110"],
    "2": ["01110", "10001", "00001", "00010", "00100", "01000", "11111"],
    "3": ["11110", "00001", "00001", "01110", "00001", "00001", "11110"],
    "4": ["00010", "00110", "01010", "10010", "11111", "00010", "00010"],
    "5": ["11111", "10000", "11110", "00001", "00001", "10001", "01110"],
    "6": ["00110", "01000", "10000", "11110", "10001", "10001", "01110"],
    "7": ["11111", "00001", "00010", "00100", "01000", "01000", "01000"],
    "8": ["01110", "10001", "10001", "01110", "10001", "10001", "01110"],
    "9": ["01110", "10001", "10001", "01111", "00001", "00010", "01100"],
    "A": ["01110", "10001", "10001", "11111", "10001", "10001", "10001"],
    "B": ["11110", "10001", "10001", "11110", "10001", "10001", "11110"],
    "C": ["01110", "10001", "10000", "10000", "10000", "10001", "01110"],
    "D": ["11100", "10010", "10001", "10001", "10001", "10010", "11100"],
    "E": ["11111", "10000", "10000", "11110", "10000", "10000", "11111"],
    "F": ["11111", "10000", "10000", "11110", "10000", "10000", "10000"],
    "G": ["01110", "10001", "10000", "10111", "10001", "10001", "01111"],
    "H": ["10001", "10001", "10001", "11111", "10001", "10001", "10001"],
    "I": ["01110", "00100", "00100", "00100", "00100", "00100", "01110"],
    "J": ["00111", "00010", "00010", "00010", "00010", "10010", "01100"],
    "K": ["10001", "10010", "10100", "11000", "10100", "10010", "10001"],
    "L": ["10000", "10000", "10000", "10000", "10000", "10000", "11111"],
    "M": ["10001", "11011", "10101", "10101", "10001", "10001", "10001"],
    "N": ["10001", "10001", "11001", "10101", "10011", "10001", "10001"],
    "O": ["01110", "10001", "10001", "10001", "10001", "10001", "01110"],
    "P": ["11110", "10001", "10001", "11110", "10000", "10000", "10000"],
    "Q": ["01110", "10001", "10001", "10001", "10101", "10010", "01101"],
    "R": ["11110", "10001", "10001", "11110", "10100", "10010", "10001"],
    "S": ["01111", "10000", "10000", "01110", "00001", "00001", "11110"],
    "T": ["11111", "00100", "00100", "00100", "00100", "00100", "00100"],
    "U": ["10001", "10001", "10001", "10001", "10001", "10001", "01110"],
    "V": ["10001", "10001", "10001", "10001", "10001", "01010", "00100"],
    "W": ["10001", "10001", "10001", "10101", "10101", "10101", "01010"],
    "X": ["10001", "10001", "01010", "00100", "01010", "10001", "10001"],
    "Y": ["10001", "10001", "01010", "00100", "00100", "00100", "00100"],
    "Z": ["11111", "00001", "00010", "00100", "01000", "10000", "11111"],
    " ": ["00000"] * 7,
    "(": ["00010", "00100", "01000", "01000", "01000", "00100", "00010"],
    ")": ["01000", "00100", "00010", "00010", "00010", "00100", "01000"],
    "-": ["00000", "00000", "00000", "11111", "00000", "00000", "00000"],
    "_": ["00000", "00000", "00000", "00000", "00000", "00000", "11111"],
    ".": ["00000", "00000", "00000", "00000", "00000", "01100", "01100"],
    "%": ["11000", "11001", "00010", "00100", "01000", "10011", "00011"],
    "/": ["00000", "00001", "00010", "00100", "01000", "10000", "00000"],
    ":": ["00000", "01100", "01100", "00000", "01100", "01100", "00000"],
    "+": ["00000", "00100", "00100", "11111", "00100", "00100", "00000"],
    ",": ["00000", "00000", "00000", "00000", "01100", "00100", "01000"],
}


def text_mask(text: str, scale: int = 2) -> np.ndarray:
    """``(7 * scale, 6 * scale * len(text))`` bool pixels of ``text`` (lower case drawn as upper case;
    characters without a glyph as blanks)."""
    blank = _GLYPHS[" "]
    cols = []
    for ch in text.upper():
        rows = _GLYPHS.get(ch, blank)
        glyph = np.array([[c == "1" for c in row] + [False] for row in rows], bool)  # 1 px spacing
        cols.append(glyph)
    mask = np.concatenate(cols, axis=1) if cols else np.zeros((7, 0), bool)
    return np.kron(mask, np.ones((scale, scale), bool)).astype(bool)


def draw_text(img: np.ndarray, text: str, x: int, y: int, color: Sequence[int] = (0, 0, 0), scale: int = 2,
              anchor: str = "left") -> None:
    """Draw ``text`` into ``img`` ``(H, W, 3)`` uint8 in place, top at row ``y``; ``x`` is the left edge,
    the centre (``anchor="center"``) or the right edge (``"right"``). Clipped to the image."""
    mask = text_mask(text, scale)
    h, w = mask.shape
    x0 = int(x) - (w // 2 if anchor == "center" else w if anchor == "right" else 0)
    y0 = int(y)
    ys, xs = np.nonzero(mask)
    ys, xs = ys + y0, xs + x0
    ok = (ys >= 0) & (ys < img.shape[0]) & (xs >= 0) & (xs < img.shape[1])
    img[ys[ok], xs[ok]] = np.asarray(color, np.uint8)


def bar_chart(groups: Sequence[str], series: Sequence[str], values: np.ndarray, colors: np.ndarray,
              title: str = "", y_label: str = "", y_max: Optional[float] = None, plot_height: int = 240,
              bar_width: int = 22, lines: Sequence[Tuple[float, str]] = ()) -> np.ndarray:
    """A grouped bar chart as an ``(H, W, 3)`` uint8 image.

    Args:
        groups: ``G`` group names along x (e.g. sensors).
        series: ``S`` series names (e.g. methods), one bar per group each, in the legend.
        values: ``(S, G)`` float; NaN draws no bar.
        colors: ``(S, 3)`` uint8 bar colours.
        lines: ``(value, label)`` horizontal reference lines (e.g. a goal), drawn in red.
    """
    values = np.asarray(values, np.float64).reshape(len(series), len(groups))
    top = y_max if y_max is not None else (np.nanmax(values) * 1.15 if np.isfinite(values).any() else 1.0)
    top = max(float(top), 1e-9)
    n_s, n_g = values.shape
    group_w = max(n_s * bar_width + 24, 12 * max((len(g) for g in groups), default=1) + 16)
    left, right, legend_h = 56, 16, 18 * n_s + (18 if y_label else 8)  # the axis label below the legend
    head = 34 if title else 8
    width = max(left + n_g * group_w + right, left + 12 * max((len(s) for s in series), default=1) + 40)
    height = head + legend_h + plot_height + 44
    img = np.full((height, width, 3), 255, np.uint8)
    if title:
        draw_text(img, title, width // 2, 8, (0, 0, 0), 2, "center")
    for i, name in enumerate(series):  # legend
        y = head + 18 * i
        img[y:y + 12, left:left + 12] = np.asarray(colors[i], np.uint8)
        draw_text(img, name, left + 20, y, (0, 0, 0), 2)
    y_base = head + legend_h + plot_height
    step = 10 ** np.floor(np.log10(top)) if top >= 1 else top / 4
    if top / step < 3:
        step /= 2
    tick = 0.0
    while tick <= top + 1e-9:  # horizontal grid lines and y ticks
        y = int(round(y_base - tick / top * plot_height))
        img[y, left - 4:width - right] = (225, 225, 225) if tick > 0 else (0, 0, 0)
        draw_text(img, f"{tick:g}", left - 8, y - 7, (80, 80, 80), 2, "right")
        tick += step
    if y_label:
        draw_text(img, y_label, 4, head + legend_h - 12, (80, 80, 80), 1)
    for g, name in enumerate(groups):
        x0 = left + 12 + g * group_w + (group_w - 24 - n_s * bar_width) // 2
        for i in range(n_s):
            v = values[i, g]
            if not np.isfinite(v):
                continue
            h = int(round(min(max(v, 0.0), top) / top * plot_height))
            xa = x0 + i * bar_width
            img[y_base - h:y_base, xa:xa + bar_width - 3] = np.asarray(colors[i], np.uint8)
            draw_text(img, f"{v:.0f}", xa + (bar_width - 3) // 2, y_base - h - 9, (40, 40, 40), 1, "center")
        draw_text(img, name, x0 + n_s * bar_width // 2, y_base + 8, (0, 0, 0), 2, "center")
    for value, label in lines:  # over the bars, labelled at the left end
        if 0 <= value <= top:
            y = int(round(y_base - value / top * plot_height))
            img[y:y + 2, left:width - right] = (200, 30, 30)
            draw_text(img, label, left + 4, y - 16, (200, 30, 30), 2)
    return img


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
        atomic.write_bytes(path, head + rec.tobytes())
    else:
        cols = [pts[:, i].astype(np.float64) for i in range(3)]
        fmt = "%.6g %.6g %.6g"
        if colors is not None:
            cols += [colors[:, i] for i in range(3)]
            fmt += " %d %d %d"
        body = "".join(fmt % row + "\n" for row in zip(*cols)) if n else ""
        atomic.write_bytes(path, head + body.encode())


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
