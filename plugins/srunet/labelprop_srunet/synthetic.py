"""Deterministic synthetic LiDAR-like scans for benchmarks and tests (no dataset needed)."""

from __future__ import annotations

import numpy as np


def synthetic_scan(num_points: int = 120_000, seed: int = 0, num_beams: int = 64) -> np.ndarray:
    """A ray-cast scan of a street: ground plane, two facades, poles; ``(N, 3)`` float32 xyz.

    Beams span elevations -25..+3 degrees from a sensor 1.73 m above the ground;
    each ray hits the nearest of: ground (z = -1.73), facades at ``|y| = 8 + 2 sin(x/7)``,
    a ring of poles, or is dropped past 80 m. 2 cm range noise.
    """
    rng = np.random.default_rng(seed)
    azimuths = max(num_points // num_beams, 8)
    elev = np.deg2rad(np.linspace(-25.0, 3.0, num_beams))[:, None]
    az = np.linspace(-np.pi, np.pi, azimuths, endpoint=False)[None, :] + rng.uniform(0, 2 * np.pi / azimuths, (num_beams, 1))
    d = np.stack(np.broadcast_arrays(np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev) + 0 * az), -1).reshape(-1, 3)
    h = 1.73
    t = np.full(len(d), np.inf)
    down = d[:, 2] < -1e-6
    t[down] = h / -d[down, 2]
    # facades (solve |y| = 8 + 2 sin(x/7) by fixed-point iterations on t)
    for sign in (1.0, -1.0):
        ok = sign * d[:, 1] > 1e-3
        tt = np.full(len(d), np.inf)
        guess = 8.0 / np.maximum(sign * d[:, 1], 1e-3)
        for _ in range(6):
            wall = 8.0 + 2.0 * np.sin(d[:, 0] * guess / 7.0)
            guess = wall / np.maximum(sign * d[:, 1], 1e-3)
        tt[ok] = guess[ok]
        t = np.minimum(t, tt)
    # poles: vertical cylinders of radius 0.15 m every 12 m along both kerbs
    for px in np.arange(-48.0, 49.0, 12.0):
        for py in (-6.0, 6.0):
            a = d[:, 0] ** 2 + d[:, 1] ** 2
            b = -2 * (d[:, 0] * px + d[:, 1] * py)
            c = px ** 2 + py ** 2 - 0.15 ** 2
            disc = b * b - 4 * a * c
            hit = disc > 0
            tt = np.full(len(d), np.inf)
            tt[hit] = (-b[hit] - np.sqrt(disc[hit])) / (2 * a[hit])
            tt[tt <= 0] = np.inf
            t = np.minimum(t, tt)
    keep = np.isfinite(t) & (t < 80.0)
    pts = d[keep] * (t[keep] + rng.normal(0, 0.02, keep.sum()))[:, None]
    return pts.astype(np.float32)
