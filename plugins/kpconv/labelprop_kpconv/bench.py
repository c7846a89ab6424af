"""Benchmark: neighbour-pyramid build and forward of ``kpconv`` / ``kpconv_small`` on a batch of clusters.

``run()`` returns a dict of timings (ms) and memory (MB) and logs a table;
``python -m labelprop_kpconv.bench`` runs it with the defaults.
"""

from __future__ import annotations

import argparse
import logging
import resource
import statistics
import time
from typing import Any, Dict, Optional, Sequence

import numpy as np
import torch

from labelprop.labelsets import LabelSet
from labelprop.stages import RunContext
from labelprop.types import PointSetBatch

log = logging.getLogger(__name__)


def synthetic_clusters(num_clusters: int, points_per_cluster: int, seed: int = 0,
                       size: float = 4.0) -> PointSetBatch:
    """``num_clusters`` LiDAR-like sets (surface samples), labels 0 ground, 1 wall, 2 pole.

    Each set samples a ``size`` m square of ground, two vertical walls and three
    poles (with 5 mm noise), placed at a random offset; ``(P, 3)`` float32 points,
    ``(P,)`` int64 labels, ``(P,)`` float32 intensity in [0, 1].
    """
    rng = np.random.default_rng(seed)
    n = int(points_per_cluster)
    pts, labels = [], []
    for _ in range(num_clusters):
        kind = rng.choice(3, size=n, p=[0.6, 0.3, 0.1])
        u, v = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        p = np.zeros((n, 3))
        g = kind == 0
        p[g] = np.stack([u[g] * size, v[g] * size, np.zeros(g.sum())], 1)
        w = kind == 1
        side = rng.integers(0, 2, n)
        wall_x = np.where(side == 0, 0.2 * size, 0.8 * size)
        p[w] = np.stack([np.where(side[w] == 0, u[w] * size, wall_x[w]),
                         np.where(side[w] == 0, 0.5 * size, u[w] * size), v[w] * 3.0], 1)
        c = kind == 2
        centres = rng.uniform(0.1 * size, 0.9 * size, (3, 2))
        which = rng.integers(0, 3, n)
        ang = u * 2 * np.pi
        p[c] = np.stack([centres[which[c], 0] + 0.15 * np.cos(ang[c]),
                         centres[which[c], 1] + 0.15 * np.sin(ang[c]), v[c] * 4.0], 1)
        p += rng.normal(scale=0.005, size=p.shape) + rng.uniform(-50, 50, 3)
        pts.append(p.astype(np.float32))
        labels.append(kind.astype(np.int64))
    points = np.concatenate(pts) if pts else np.zeros((0, 3), np.float32)
    lab = np.concatenate(labels) if labels else np.zeros(0, np.int64)
    return PointSetBatch(points=points, lengths=np.full(num_clusters, n), labels=lab,
                         intensity=rng.uniform(0, 1, len(points)).astype(np.float32))


def toy_label_set(num_classes: int = 3) -> LabelSet:
    """A label set with ``num_classes`` anonymous classes (for tests and benchmarks)."""
    return LabelSet(name=f"toy{num_classes}", classes=tuple(f"c{i}" for i in range(num_classes)), dynamic=(),
                    learning_map={i: i for i in range(num_classes)}, write_ids={i: i for i in range(num_classes)},
                    colors=np.zeros((num_classes, 3), np.uint8))


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run(num_clusters: int = 20, points_per_cluster: int = 4000, device: str = "cpu",
        variants: Sequence[str] = ("kpconv_small", "kpconv"), repeats: int = 3, num_classes: int = 19,
        seed: int = 0, backward: bool = True, threads: Optional[int] = None) -> Dict[str, Any]:
    """Time ``prepare`` (pyramid) and ``forward`` (eval, no grad) per variant; median of ``repeats``.

    Returns ``{"num_clusters", "points_per_cluster", "device", "threads", variant: {"params",
    "pyramid_ms", "forward_ms", "train_step_ms", "level_points", "neighbor_width", "peak_mb"}}``.
    ``peak_mb`` is ``torch.cuda.max_memory_allocated`` on CUDA and the process peak RSS on CPU.
    ``threads`` sets torch's intra-op threads for the run (restored afterwards); on a
    shared CPU, 1 avoids OpenMP contention.
    """
    previous = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(int(threads))
    try:
        return _run(num_clusters, points_per_cluster, device, variants, repeats, num_classes, seed, backward)
    finally:
        torch.set_num_threads(previous)


def _run(num_clusters: int, points_per_cluster: int, device: str, variants: Sequence[str], repeats: int,
         num_classes: int, seed: int, backward: bool) -> Dict[str, Any]:
    from labelprop_kpconv.segmenter import KPConvSegmenter, KPConvSmallSegmenter

    classes = {"kpconv": KPConvSegmenter, "kpconv_small": KPConvSmallSegmenter}
    batch = synthetic_clusters(num_clusters, points_per_cluster, seed)
    out: Dict[str, Any] = {"num_clusters": num_clusters, "points_per_cluster": points_per_cluster,
                           "device": device, "threads": torch.get_num_threads()}
    dev = torch.device(device)
    for name in variants:
        seg = classes[name](device=device)
        seg.bind(RunContext(label_set=toy_label_set(num_classes), seed=seed, device=device))
        net = seg.network
        pyr_t, fwd_t, train_t = [], [], []
        prepared = None
        if dev.type == "cuda":
            torch.cuda.reset_peak_memory_stats(dev)
        for _ in range(repeats):
            t0 = time.perf_counter()
            prepared = seg.prepare(batch)
            pyr_t.append((time.perf_counter() - t0) * 1e3)
        moved = seg.to_device(prepared, dev)
        net.eval()
        for _ in range(repeats):
            _sync(dev)
            t0 = time.perf_counter()
            with torch.no_grad():
                seg.forward(moved)
            _sync(dev)
            fwd_t.append((time.perf_counter() - t0) * 1e3)
        if backward:
            net.train()
            labels = torch.as_tensor(batch.labels, device=dev) % num_classes
            for _ in range(max(1, repeats - 1)):
                _sync(dev)
                t0 = time.perf_counter()
                loss = torch.nn.functional.cross_entropy(seg.forward(moved), labels)
                loss.backward()
                net.zero_grad(set_to_none=True)
                _sync(dev)
                train_t.append((time.perf_counter() - t0) * 1e3)
        peak = torch.cuda.max_memory_allocated(dev) / 2**20 if dev.type == "cuda" else _rss_mb()
        res = {
            "params": sum(p.numel() for p in net.parameters()),
            "pyramid_ms": statistics.median(pyr_t),
            "forward_ms": statistics.median(fwd_t),
            "train_step_ms": statistics.median(train_t) if train_t else float("nan"),
            "level_points": [int(p.shape[0]) for p in prepared.points],
            "neighbor_width": [int(n.shape[1]) for n in prepared.neighbors],
            "peak_mb": peak,
        }
        out[name] = res
        log.info("%-13s params %.2fM | pyramid %.0f ms | forward %.0f ms | train step %.0f ms | peak %.0f MB | "
                 "level points %s | neighbour widths %s", name, res["params"] / 1e6, res["pyramid_ms"],
                 res["forward_ms"], res["train_step_ms"], peak, res["level_points"], res["neighbor_width"])
        del seg, net, prepared, moved
    return out


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-clusters", type=int, default=20)
    parser.add_argument("--points-per-cluster", type=int, default=4000)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--variants", nargs="+", default=["kpconv_small", "kpconv"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    run(args.num_clusters, args.points_per_cluster, args.device, args.variants, args.repeats, threads=args.threads)


if __name__ == "__main__":
    main()
