"""Shared fixtures: the real scans in ../shared (skipped when absent) and tiny written sequences."""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path
from typing import Callable, Dict, List, Optional

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
REAL_DATA = Path(os.environ.get("LABELPROP_REAL_DATA", REPO.parent / "shared" / "data" / "real"))
REAL_KITTI = REAL_DATA / "kitti-hdl64-6f-sqsgv3"


@pytest.fixture
def real_kitti() -> Path:
    """The six real KITTI HDL-64 scans (three labelled); read in place, never copied."""
    if not (REAL_KITTI / "sequences" / "00" / "velodyne").is_dir():
        pytest.skip(f"real scans not found at {REAL_KITTI} (set LABELPROP_REAL_DATA to the folder holding them)")
    return REAL_KITTI


@pytest.fixture
def tiny_sequence(tmp_path: Path) -> Path:
    """A 4-frame labelled SemanticKITTI tree written by the tests' own code (see write_tiny_sequence)."""
    root = tmp_path / "tiny"
    write_tiny_sequence(root)
    return root


def write_tiny_sequence(root: Path, frames: int = 4, points: int = 2000, seed: int = 0, sequence: str = "00") -> Path:
    """A synthetic street: a road plane (raw 40), a wall (raw 50), a car box (raw 10) moving along x.

    The ego moves 1 m per frame along x; poses are exact (identity ``Tr``).
    """
    from labelprop.io import semantickitti as skio

    rng = np.random.default_rng(seed)
    seq = root / "sequences" / sequence
    poses = []
    for f in range(frames):
        pose = np.eye(4)
        pose[0, 3] = float(f)
        poses.append(pose)
        n_road, n_wall = points // 2, points // 4
        n_car = points - n_road - n_wall
        road = np.c_[rng.uniform(-20, 20, n_road), rng.uniform(-5, 5, n_road), np.full(n_road, -1.7)]
        wall = np.c_[rng.uniform(-20, 20, n_wall), np.full(n_wall, 8.0), rng.uniform(-1.7, 2.0, n_wall)]
        car = np.c_[rng.uniform(4, 8, n_car) + 0.5 * f, rng.uniform(-1, 1, n_car), rng.uniform(-1.7, -0.2, n_car)]
        world = np.concatenate([road, wall, car]).astype(np.float32)
        local = world - np.array([pose[0, 3], 0, 0], np.float32)
        raw = np.concatenate([np.full(n_road, 40), np.full(n_wall, 50), np.full(n_car, 252)]).astype(np.uint32)
        skio.write_points(seq / "velodyne" / f"{f:06d}.bin", local, rng.uniform(0, 1, len(local)))
        skio.write_labels(seq / "labels" / f"{f:06d}.label", raw)
    skio.write_poses(seq / "poses.txt", np.stack(poses))
    skio.write_calib(seq / "calib.txt")
    skio.write_times(seq / "times.txt", np.arange(frames) * 0.1)
    return root


def run_cli(args: List[str], cwd: Optional[Path] = None, env: Optional[Dict[str, str]] = None,
            timeout: float = 300) -> subprocess.CompletedProcess:
    """Run a console script of the venv (``labelprop-infer`` ...) and capture its output."""
    exe = Path(sys.executable).parent / args[0]
    full_env = dict(os.environ)
    full_env.update(env or {})
    return subprocess.run([str(exe), *args[1:]], cwd=cwd, env=full_env, capture_output=True, text=True, timeout=timeout)


def call_main(main: Callable[[], None], args: List[str], monkeypatch, capsys) -> subprocess.CompletedProcess:
    """Run a console script's ``main`` in this process with ``sys.argv = args``: its exit status and output.

    The environment the app sets for the processes it starts (run stamp, allocator thresholds, Hydra's
    traceback switch) is put back afterwards, so that no later test or subprocess inherits it.
    """
    monkeypatch.setattr(sys, "argv", list(args))
    capsys.readouterr()  # only this run's output
    environ = dict(os.environ)
    code = 0
    try:
        main()
    except SystemExit as stop:
        code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    finally:
        os.environ.clear()
        os.environ.update(environ)
    out = capsys.readouterr()
    return subprocess.CompletedProcess(list(args), code, out.out, out.err)


def run_in_process(args: List[str], monkeypatch, capsys) -> subprocess.CompletedProcess:
    """:func:`run_cli`'s result for the console script ``args[0]``, with its ``main`` called in this process.

    The same argv, exit status and stderr, without an interpreter start and the imports of torch and
    the plugins (~5 s an app on a 2-core machine). For the checks of what an app answers; what only
    a fresh process shows (the console script itself, output at start-up or exit, signals) is
    checked with :func:`run_cli`.
    """
    (entry,) = importlib.metadata.entry_points(group="console_scripts", name=args[0])
    return call_main(entry.load(), args, monkeypatch, capsys)
