"""Fault injection: nothing lost, nothing mixed, one clear line.

Each case a careless user or a failing machine produces (issue 22) is reproduced here: disk full (a
write that raises ENOSPC), kill -9 and Ctrl-C mid-run, unreadable files (simulated: the tests run as
root, which bypasses permissions), same-second starts, reused run dirs, bad overrides, files that are
not checkpoints, errors inside a stage's thread, a killed sample-cache generation.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import List, Tuple

import numpy as np
import pytest

from labelprop.errors import ConfigError, DataError
from labelprop.io import atomic
from labelprop.io import semantickitti as skio

from conftest import call_main, run_cli, write_tiny_sequence

POINTS = 2000


def app(main, argv: List[str], monkeypatch, capsys) -> Tuple[int, str]:
    """Run a console script's ``main`` in this process; (exit status, stderr)."""
    res = call_main(main, ["labelprop-app", *argv], monkeypatch, capsys)
    return res.returncode, res.stderr


def infer_main():
    from labelprop.apps.infer import main

    return main


def one_error_line(err: str) -> str:
    """The ``labelprop: error:`` line, checked to be the only error output (no traceback)."""
    assert "Traceback" not in err, err
    lines = [line for line in err.strip().splitlines() if line.startswith("labelprop: error: ")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def tiny(tmp_path) -> Path:
    return write_tiny_sequence(tmp_path / "tiny", frames=4, points=POINTS)


def labels_of(run: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted((run / "sequences/00/predictions").glob("*.label"))}


# ------------------------------------------------------------------------------------------ atomic files
def test_failed_write_keeps_the_previous_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "000004.label"
    skio.write_labels(target, np.arange(1000, dtype=np.uint32))
    before = target.read_bytes()
    real_open = open

    class FullDisk:
        def __init__(self, fh):
            self.fh = fh

        def write(self, data):
            self.fh.write(bytes(memoryview(data).cast("B"))[:96])
            raise OSError(errno.ENOSPC, "No space left on device", str(target))

        def __getattr__(self, name):
            return getattr(self.fh, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

    monkeypatch.setattr(atomic, "open", lambda *a, **k: FullDisk(real_open(*a, **k)), raising=False)
    with pytest.raises(OSError, match="No space left"):
        skio.write_labels(target, np.zeros(1000, dtype=np.uint32))
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000004.label"]


def test_disk_full_during_infer_is_one_line_and_no_truncated_prediction(tiny, tmp_path, monkeypatch, capsys):
    """Case 2: the fourth prediction hits a full disk; the three before are whole, no file is partial."""
    real_open = open
    calls = {"labels": 0}

    def open_filling_up(path, mode="r", **kw):
        fh = real_open(path, mode, **kw)
        if f".label{atomic.TMP_MARK}" in str(path):
            calls["labels"] += 1
            if calls["labels"] == 4:
                fh.write(b"\0" * 64)
                fh.close()
                raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return fh

    monkeypatch.setattr(atomic, "open", open_filling_up, raising=False)
    run = tmp_path / "run"
    code, err = app(infer_main(), [f"dataset.root={tiny}", "pipeline=single_scan", "progress=false",
                                   f"hydra.run.dir={run}"], monkeypatch, capsys)
    line = one_error_line(err)
    assert code == 1 and "No space left on device (disk full)" in line and "overwrite=true" in line
    assert line.startswith(f"labelprop: error: {run / 'sequences/00/predictions/000003.label'}: ")
    pred = run / "sequences/00/predictions"
    assert sorted(p.name for p in pred.iterdir()) == ["000000.label", "000001.label", "000002.label"]
    assert all(p.stat().st_size == 4 * POINTS for p in pred.iterdir())
    assert not (run / "metrics.json").exists()


# --------------------------------------------------------------------------------------------- run dirs
def test_existing_infer_run_is_refused_and_overwrite_removes_stale_outputs(tiny, tmp_path, monkeypatch, capsys):
    """Cases 4 and 1 (infer side): a reused run dir is refused; overwrite=true leaves no stale prediction."""
    run = tmp_path / "run"
    base = [f"dataset.root={tiny}", "pipeline=single_scan", "progress=false", f"hydra.run.dir={run}"]
    code, err = app(infer_main(), base, monkeypatch, capsys)
    assert code == 0, err
    assert len(labels_of(run)) == 4 and (run / "infer.log").is_file()  # the app's own name, not "common"
    first = (run / "metrics.json").read_bytes()
    code, err = app(infer_main(), base + ["dataset.num_frames=2"], monkeypatch, capsys)
    line = one_error_line(err)
    assert code == 2 and "already holds a run" in line and "overwrite=true" in line
    assert (run / "metrics.json").read_bytes() == first and len(labels_of(run)) == 4
    code, err = app(infer_main(), base + ["dataset.num_frames=2", "overwrite=true"], monkeypatch, capsys)
    assert code == 0, err
    assert sorted(labels_of(run)) == ["000000.label", "000001.label"]
    assert json.loads((run / "metrics.json").read_text())["frames"] == 2


def test_existing_train_run_is_refused_before_anything_is_touched(tmp_path, tiny, monkeypatch, capsys):
    """Case 1: the documented resume command without resume=true no longer overwrites a finished run."""
    from labelprop.apps.train import main

    run = tmp_path / "train"
    (run / "checkpoints").mkdir(parents=True)
    files = {"checkpoints/last.ckpt": b"step 8", "checkpoints/best.ckpt": b"best", "segmenter_best.pt": b"w",
             "metrics.json": b"{}"}
    for name, data in files.items():
        (run / name).write_bytes(data)
    code, err = app(main, [f"dataset.root={tiny}", f"hydra.run.dir={run}"], monkeypatch, capsys)
    line = one_error_line(err)
    assert code == 2 and "resume=true" in line and "overwrite=true" in line
    assert all((run / name).read_bytes() == data for name, data in files.items())
    assert not (run / ".hydra").exists()  # refused before Hydra wrote into the earlier run
    code, err = app(main, [f"dataset.root={tiny}", f"hydra.run.dir={run}", "resume=true", "overwrite=true"],
                    monkeypatch, capsys)
    assert code == 1 and "contradict" in one_error_line(err)


def test_overwrite_removes_every_train_output(tmp_path):
    from labelprop.apps.preflight import AppSpec, guard_run_dir

    spec = AppSpec("train", outputs=("config.yaml", "metrics.json", "checkpoints", "segmenter_best.pt", "logs"),
                   resumable=True)
    run = tmp_path
    (run / "train.log").write_text("kept: Hydra appends to it")
    (run / "config.yaml").write_text("a run that failed before writing anything")
    guard_run_dir(run, spec, overwrite=False, resume=False)  # the log and config.yaml alone: no earlier outputs
    (run / "checkpoints").mkdir()
    (run / "checkpoints/last.ckpt").write_bytes(b"x")
    (run / "segmenter_best.pt").write_bytes(b"x")
    with pytest.raises(ConfigError, match=r"already holds a run \(config.yaml, checkpoints, segmenter_best.pt\)"):
        guard_run_dir(run, spec, overwrite=False, resume=False)
    guard_run_dir(run, spec, overwrite=False, resume=True)  # resume keeps everything
    assert (run / "checkpoints/last.ckpt").exists()
    guard_run_dir(run, spec, overwrite=True, resume=False)
    assert sorted(p.name for p in run.iterdir()) == ["train.log"]


def test_same_second_starts_get_their_own_run_dirs(tiny, tmp_path, monkeypatch, capsys):
    """Case 3: two runs started in the same second (here: the same microsecond, the clock frozen, in one
    process) get their own default run dirs, each with its own config and outputs."""
    import datetime

    from labelprop.apps import common

    class Frozen(datetime.datetime):
        @classmethod
        def now(cls, tz=None):
            return datetime.datetime(2026, 12, 19, 12, 0, 0, 0)

    monkeypatch.setattr(common.datetime, "datetime", Frozen)
    monkeypatch.chdir(tmp_path)
    for n in (2, 3):
        code, err = app(infer_main(), [f"dataset.root={tiny}", "pipeline=single_scan", "progress=false",
                                       f"dataset.num_frames={n}"], monkeypatch, capsys)
        assert code == 0, err
    runs = sorted((tmp_path / "runs/infer").iterdir())
    assert len(runs) == 2 and all(r.name.startswith("2026-12-19_12-00-00.000000-") for r in runs)
    for run in runs:
        frames = json.loads((run / "metrics.json").read_text())["frames"]
        assert f"num_frames: {frames}" in (run / "config.yaml").read_text()
        assert len(labels_of(run)) == frames


def test_run_dir_that_is_a_file_or_unwritable(tiny, tmp_path, monkeypatch, capsys):
    """Case 10: a file as hydra.run.dir, a folder under a file, an unwritable parent (simulated)."""
    from labelprop.apps import preflight

    afile = tmp_path / "afile"
    afile.write_text("x")
    code, err = app(infer_main(), [f"dataset.root={tiny}", f"hydra.run.dir={afile}"], monkeypatch, capsys)
    assert code == 2 and "is a file, not a folder" in one_error_line(err)
    code, err = app(infer_main(), [f"dataset.root={tiny}", f"hydra.run.dir={afile}/run"], monkeypatch, capsys)
    assert code == 2 and "Not a directory" in one_error_line(err)

    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / "ro"))

    monkeypatch.setattr(preflight.tempfile, "mkstemp", denied)
    with pytest.raises(ConfigError, match=r"hydra.run.dir=.*ro/run: cannot write there: Permission denied"):
        preflight.check_run_dir(tmp_path / "ro" / "run")


# ------------------------------------------------------------------------------------ one-line errors
def test_bad_overrides_are_one_line_and_create_no_run_dir(tiny, tmp_path, monkeypatch, capsys):
    """Plugin-author finding: Hydra's multi-line errors, and its +key hint, end as one line, no folder."""
    run = tmp_path / "run"
    cases = {
        "fuser.not_a_key=1": "unknown key fuser.not_a_key",
        "fuser.override_threshold=abc": "could not be converted to Float",
        "+clusterer.nope=1": "takes no argument 'nope'",
        "notanoverride": "cannot parse override",
        "pipeline=nope": "Could not find 'pipeline/nope'",
    }
    for override, expected in cases.items():
        code, err = app(infer_main(), [f"dataset.root={tiny}", override, f"hydra.run.dir={run}"], monkeypatch,
                        capsys)
        line = one_error_line(err)
        assert code == 2 and expected in line, line
        assert "+fuser" not in line and "+clusterer" not in line  # no hint that composes and then fails
        assert not run.exists(), override


def test_error_inside_a_stage_thread_is_one_line_and_debug_keeps_the_traceback(tiny, tmp_path, monkeypatch,
                                                                                 capsys):
    from labelprop.builtin import clusterer

    def broken(self, *args, **kwargs):
        raise ValueError("clusterer bug")

    monkeypatch.setattr(clusterer.KMeansClusterer, "cluster", broken)
    argv = [f"dataset.root={tiny}", "progress=false", "odometry=poses", f"hydra.run.dir={tmp_path / 'a'}"]
    code, err = app(infer_main(), argv, monkeypatch, capsys)
    line = one_error_line(err)
    assert code == 1 and "ValueError: clusterer bug (raised at test_faults.py" in line and "--debug" in line
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    argv[-1] = f"hydra.run.dir={tmp_path / 'b'}"
    with pytest.raises(ValueError, match="clusterer bug"):  # the developer's traceback
        app(infer_main(), argv + ["--debug"], monkeypatch, capsys)
    os.environ.pop("HYDRA_FULL_ERROR", None)


def test_not_a_checkpoint_is_one_line_without_unsafe_advice(tiny, tmp_path, monkeypatch, capsys):
    """Case 8."""
    junk = tmp_path / "random.pt"
    junk.write_bytes(os.urandom(4096))
    code, err = app(infer_main(), [f"dataset.root={tiny}", "pipeline=single_scan", "segmenter=kpconv_small",
                                   f"segmenter.checkpoint={junk}", f"hydra.run.dir={tmp_path / 'r'}"],
                    monkeypatch, capsys)
    line = one_error_line(err)
    assert code == 1 and "is not a checkpoint" in line and "weights_only" not in line


def test_empty_selection_is_an_error(tiny, tmp_path, monkeypatch, capsys):
    """Case 6: first_frame past the end, and an unreadable velodyne/ folder (simulated)."""
    code, err = app(infer_main(), [f"dataset.root={tiny}", "dataset.first_frame=50",
                                   f"hydra.run.dir={tmp_path / 'r'}"], monkeypatch, capsys)
    line = one_error_line(err)
    assert code == 1 and "dataset.first_frame=50" in line and "selects none" in line
    assert not (tmp_path / "r" / "metrics.json").exists()
    from labelprop.datasets import semantickitti as skds

    def denied(path):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr(skds.os, "scandir", denied)
    with pytest.raises(DataError, match=r"velodyne: cannot list scans \(Permission denied\)"):
        skds.SemanticKittiDataset(str(tiny)).frame_ids("00")


def test_unreadable_files_are_data_errors(tiny, monkeypatch):
    """Case 7: .bin, .label and poses.txt that cannot be read (simulated: root reads everything)."""
    seq = tiny / "sequences/00"

    def denied(path, *args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    with monkeypatch.context() as m:
        m.setattr(np, "fromfile", denied)
        with pytest.raises(DataError, match=r"000000\.bin: cannot read scan \(Permission denied\)"):
            skio.read_points(seq / "velodyne/000000.bin")
        with pytest.raises(DataError, match=r"000000\.label: cannot read labels \(Permission denied\)"):
            skio.read_labels(seq / "labels/000000.label")
    with monkeypatch.context() as m:
        m.setattr(Path, "read_text", denied)
        with pytest.raises(DataError, match=r"poses\.txt: cannot read poses \(Permission denied\)"):
            skio.read_poses(seq / "poses.txt")


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their mode; the simulated case runs")
def test_unreadable_scan_by_mode(tiny):
    path = tiny / "sequences/00/velodyne/000000.bin"
    path.chmod(0)
    with pytest.raises(DataError, match="cannot read scan"):
        skio.read_points(path)


def test_missing_tr_is_an_error_unless_calib_identity(tiny):
    """Case 5: a calib.txt without Tr no longer turns camera poses into lidar poses silently."""
    from labelprop.datasets.semantickitti import SemanticKittiDataset

    calib = tiny / "sequences/00/calib.txt"
    calib.write_text("".join(line + "\n" for line in calib.read_text().splitlines() if not line.startswith("Tr")))
    with pytest.raises(DataError, match=r"calib\.txt: no 'Tr:' line .* dataset\.calib=identity"):
        SemanticKittiDataset(str(tiny)).poses("00")
    assert SemanticKittiDataset(str(tiny)).read("00", 1).pose is None  # no silently wrong pose either
    poses = SemanticKittiDataset(str(tiny), calib="identity").poses("00")
    assert np.allclose(poses[1][:3, 3], [1.0, 0.0, 0.0])
    calib.unlink()
    with pytest.raises(DataError, match=r"calib\.txt: missing"):
        SemanticKittiDataset(str(tiny)).poses("00")
    with pytest.raises(ConfigError, match="dataset.calib='camera'"):
        SemanticKittiDataset(str(tiny), calib="camera")


# ------------------------------------------------------------------------------- kill -9 and Ctrl-C
def _start_infer(tiny: Path, run: Path, *extra: str) -> subprocess.Popen:
    exe = Path(sys.executable).parent / "labelprop-infer"
    return subprocess.Popen([str(exe), f"dataset.root={tiny}", "progress=false", "odometry=poses",
                             f"hydra.run.dir={run}", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # its own process group, as on a terminal


def _interrupt_at_first_predictions(procs: dict, runs: dict, signals: dict, timeout: float = 240) -> None:
    """Send each process its signal (to its process group) as soon as its first prediction file exists."""
    pending = set(procs)
    t0 = time.monotonic()
    while pending and time.monotonic() - t0 < timeout:
        for name in sorted(pending):
            if procs[name].poll() is not None:
                pytest.fail(f"run {name} ended before it could be interrupted: {procs[name].stderr.read()}")
            if any((runs[name] / "sequences/00/predictions").glob("*.label")):
                os.killpg(procs[name].pid, signals[name])
                pending.discard(name)
        time.sleep(0.01)
    if pending:
        pytest.fail(f"no prediction appeared in time for {sorted(pending)}")


def test_kill_and_ctrl_c_mid_run_then_overwrite_equals_a_clean_run(tmp_path, monkeypatch, capsys):
    """kill -9 and SIGINT mid-run leave only complete files; a rerun with overwrite=true gives the
    predictions of a clean run (the labelprop pipeline, ground-truth segmenter)."""
    frames = 40
    tiny = write_tiny_sequence(tmp_path / "long", frames=frames, points=POINTS)
    clean, killed, stopped = tmp_path / "clean", tmp_path / "killed", tmp_path / "stopped"
    procs = {"killed": _start_infer(tiny, killed), "stopped": _start_infer(tiny, stopped)}
    signals = {"killed": signal.SIGKILL, "stopped": signal.SIGINT}  # SIGINT to the group: Ctrl-C on a terminal
    _interrupt_at_first_predictions(procs, {"killed": killed, "stopped": stopped}, signals)
    _, err = procs["stopped"].communicate(timeout=120)
    line = one_error_line(err)
    assert procs["stopped"].returncode == 130, err[-3000:]
    assert line.startswith("labelprop: error: interrupted (Ctrl-C);") and "prediction file(s)" in line
    assert "overwrite=true" in line
    procs["killed"].wait(timeout=60)
    for run in (killed, stopped):  # whatever is at a final path is complete
        files = list((run / "sequences/00/predictions").glob("*.label"))
        assert files and all(p.stat().st_size == 4 * POINTS for p in files)
        assert not (run / "metrics.json").exists()
    base = [f"dataset.root={tiny}", "progress=false", "odometry=poses"]
    code, err = app(infer_main(), base + [f"hydra.run.dir={clean}"], monkeypatch, capsys)
    assert code == 0, err
    code, err = app(infer_main(), base + [f"hydra.run.dir={killed}", "overwrite=true"], monkeypatch, capsys)
    assert code == 0, err
    assert len(labels_of(clean)) == frames and labels_of(killed) == labels_of(clean)
    hidden = [p.name for p in (killed / "sequences/00/predictions").iterdir() if p.name.startswith(".")]
    assert hidden == []  # the overwrite removed the killed run's temporary file with its outputs


# ------------------------------------------------------------------------------------- sample caches
def test_stale_generation_folder_of_a_killed_process_is_removed(tmp_path):
    """Case 11: ``<key>.tmp-<pid>`` of a dead generation goes; a live generation's folder stays."""
    from labelprop.training.samples import remove_stale_generations

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    folder = tmp_path / "labelprop-0123456789abcdef"
    stale, live = (folder.with_name(f"{folder.name}.tmp-{pid}") for pid in (dead.pid, os.getppid()))
    for f in (stale, live):
        (f / "points.f32").parent.mkdir(parents=True)
        (f / "points.f32").write_bytes(b"partial")
    assert remove_stale_generations(folder) == [stale]
    assert not stale.exists() and live.exists()


# ------------------------------------------------------------------------------------ plugin surface
def test_is_dynamic_of_an_ignored_label_is_false():
    from labelprop.labelsets import load_label_set

    ls = load_label_set("semantickitti")
    assert ls.is_dynamic[ls.dynamic_ids].all() and ls.is_dynamic[ls.dynamic_ids[-1]]
    assert not ls.is_dynamic[-1]  # -1 (ignored) is never read as the last class
    assert len(ls.is_dynamic) == ls.num_classes + 1


def test_help_names_the_app(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["labelprop-infer", "--help"])
    with pytest.raises(SystemExit):
        infer_main()()
    out = capsys.readouterr().out
    assert "labelprop-infer is powered by Hydra" in out and "common" not in out


# ----------------------------------------------------------------------------------- odometry warm-up
def test_kiss_icp_warm_up_guard_on_a_drive_that_starts_at_speed(tmp_path, monkeypatch, capsys):
    """A simulated drive at 10 m/s from its first scan: KISS-ICP's zero-velocity start misjudges the first
    steps by decimetres. With the guard no step misjudged by more than 0.25 m enters the reference, and
    metrics.json reports every frame's odometry health; without it such a step is accepted."""
    import importlib.resources

    import yaml

    from labelprop.builtin.kiss_icp import KissIcpOdometry, rigid_delta
    from labelprop.datasets.semantickitti import SemanticKittiDataset
    from labelprop.simulator import simulate_sequence
    from labelprop.stages import RunContext

    sensor = yaml.safe_load((importlib.resources.files("labelprop.conf") / "sensor/hdl32.yaml").read_text())
    sensor["columns"] = 512  # ~15k points a scan: fast, and still the at-speed start of the issue
    simulate_sequence(tmp_path / "sim", sensor, 0, frames=6, speed=10.0, start=100.0)
    dataset = SemanticKittiDataset(str(tmp_path / "sim"))
    truth = dataset.poses("00")

    def step_errors(poses):
        return [rigid_delta(np.linalg.solve(truth[f - 1], truth[f]), np.linalg.solve(poses[f - 1], poses[f]))[0]
                for f in range(1, len(poses))]

    unguarded = KissIcpOdometry(warmup_iterations=0, warmup_frames=0)
    unguarded.bind(RunContext(label_set=dataset.label_set))
    results = [unguarded.estimate(dataset.read("00", f)) for f in range(6)]
    errors = step_errors([r.pose for r in results])
    assert max(e for e, r in zip(errors, results[1:]) if r.ok) > 0.25  # the issue: accepted, misplaced

    run = tmp_path / "run"
    code, err = app(infer_main(), [f"dataset.root={tmp_path / 'sim'}", "odometry=kiss_icp", "progress=false",
                                   f"hydra.run.dir={run}"], monkeypatch, capsys)
    assert code == 0, err
    metrics = json.loads((run / "metrics.json").read_text())
    health = metrics["odometry_health"]
    assert [h["frame"] for h in health] == list(range(6))
    assert all({"step_m", "warmup", "ok"} <= set(h) for h in health)
    assert {"departure_m", "departure_deg", "prior_iterations"} <= set(health[1])
    guarded = step_errors(list(skio.read_poses(run / "sequences/00/poses.txt")))  # lidar poses, as written
    accepted = [e for e, h in zip(guarded, health[1:]) if h["ok"]]
    assert accepted and max(accepted) < 0.25
    assert not health[1]["ok"] and health[1]["warmup"] == 1  # the start at speed is held out
    assert any("odometry warm-up" in f["reason"] for f in metrics["odometry_failures"])


def test_plugin_docs_cover_the_label_set_and_the_contract_edge_cases():
    """Plugin-author finding: the LabelSet API and the stage contracts' edge cases are documented, and the
    Clusters contract does not speak of K-means to every clusterer."""
    from labelprop.types import Clusters

    doc = (Path(__file__).resolve().parents[1] / "docs/plugins.md").read_text()
    for name in ("is_dynamic", "dynamic_ids", "classes", "load_label_set", "is_dynamic[labels]", "M = 0"):
        assert name in doc, name
    assert "K-means" not in Clusters.__doc__.split("the built-in")[0]


def test_preflight_reads_the_command_line_as_hydra_does():
    from labelprop.apps.preflight import parse_command_line

    cmd = parse_command_line(["-m", "fuser.rule=override,confidence", "seed=1"])
    assert cmd.multirun and cmd.runs and cmd.overrides == ["fuser.rule=override,confidence", "seed=1"]
    for flags in (["--help"], ["--cfg", "job"], ["-cn", "other"], ["--config-name=other"]):
        assert not parse_command_line(flags + ["seed=1"]).runs, flags  # Hydra alone handles these
