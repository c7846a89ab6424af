"""labelprop-bench runs every installed suite and writes bench.json (tiny sizes: a smoke run, not a timing)."""

import json

from conftest import run_cli, run_in_process


def test_bench_writes_every_suite(tmp_path):
    run = tmp_path / "bench"
    res = run_cli([
        "labelprop-bench", f"hydra.run.dir={run}",
        "options.geometric={frames: 3, memory_frames: 4, baseline_frames: 1}",
        "options.kpconv={num_clusters: 2, points_per_cluster: 300, variants: [kpconv_small], repeats: 1, backward: false}",
        "options.srunet={num_voxels: 3000, compare_spconv: false, repeats: 1, network_repeats: 1}",
        # one torch thread: on a shared 2-core machine the 2-thread pool's barriers made the srunet suite
        # ~10x slower (22 s vs 1.7 s measured); nothing asserted below depends on the thread count
        "options.kpconv.threads=1", "options.srunet.threads=1",
    ], timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    bench = json.loads((run / "bench.json").read_text())
    assert set(bench["suites"]) == {"geometric", "kpconv", "srunet"}
    for figures in bench["suites"].values():
        assert figures["suite_seconds"] > 0
    geo = bench["suites"]["geometric"]
    assert geo["source"] == "simulator:hdl64" and geo["frames_measured"] == 1  # 3 frames: the last (window of 2)
    assert geo["pipeline_overlap"] is True  # the bench's default: the clusterer and densifier beside the insert's preparation
    # the summary a person reads: per-stage ms, the total against the 100 ms goal
    out = res.stdout + res.stderr
    assert f"{geo['geometric_total_ms_median']:.1f} ms   (goal 100 ms: " in out
    assert f"{geo['ms_per_frame_median']['propagator']:.1f} ms" in out
    # the propagator's own breakdown: its steps, which add up to (almost all of) the stage's time
    steps = geo["propagator_steps_ms_median"]
    assert {"lookup", "reference", "plan", "pass1", "pass2"} <= set(steps)
    assert 0 < sum(steps.values()) <= geo["ms_per_frame_median"]["propagator"] * 1.05 + 0.5
    assert "propagator steps (ms): lookup" in out
    # the whole frame's wall and CPU time (all threads): spinning helper threads show as extra CPU
    assert geo["frame_wall_ms_median"] >= geo["geometric_total_ms_median"] * 0.95
    assert geo["frame_process_cpu_ms_median"] > 0
    assert f"whole frame: {geo['frame_wall_ms_median']:.1f} ms wall" in out
    # the machine's speed before and after the frames, to compare runs on a drifting shared CPU
    cal = geo["calibration_ms"]
    assert cal["start"] > 0 and cal["end"] > 0
    assert f"a fixed numpy workload took {cal['start']:.1f} ms before the frames" in out
    # and with both cores running it at once: a second core taken elsewhere shows there
    assert cal["both_cores_start"] > 0 and cal["both_cores_end"] > 0
    assert f"on both cores at once {cal['both_cores_start']:.1f} and {cal['both_cores_end']:.1f} ms" in out
    # and the picture of what dominates, beside the figures
    from labelprop.viz import read_png

    picture = read_png(run / "geometric.png")
    assert picture.ndim == 3 and picture.shape[2] == 3 and picture.shape[0] > 200
    assert (picture != 255).any()  # not a blank image


def test_unknown_suite_is_one_line(tmp_path, monkeypatch, capsys):
    res = run_in_process(["labelprop-bench", "suites=[nope]", f"hydra.run.dir={tmp_path}"], monkeypatch, capsys)
    assert res.returncode == 1
    assert "unknown benchmark suite(s) ['nope']; available: geometric, kpconv, pipeline, srunet" in res.stderr


def _ab_tool():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "tools" / "ab_geometric.py"
    spec = importlib.util.spec_from_file_location("ab_geometric", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_ab_tool_pairs_two_checkouts_in_one_process(tmp_path):
    """tools/ab_geometric.py runs two copies of the package side by side on the same scans: the same
    checkout twice gives identical labels, a figure per stage, and leaves the test process's own
    labelprop modules in place."""
    import sys
    from pathlib import Path

    import pytest

    import labelprop.pipeline

    tool = _ab_tool()
    root = str(Path(__file__).resolve().parents[1])
    result = tool.main(["--before", root, "--after", root, "--sensor", "none", "--frames", "3", "--warm", "1",
                        "--num-scans", "2", "--json", str(tmp_path / "ab.json")])
    assert result["identical"] == {"propagated": True, "fused": True}
    assert result["frames_measured"] == 2 and result["points_per_scan"] > 100_000
    stages = result["stages"]
    assert set(stages) == {"accumulator", "propagator", "clusterer", "densifier", "fuser", "total", "frame wall"}
    assert stages["frame wall"]["before_ms"] >= stages["total"]["before_ms"]  # the whole call holds the stages
    assert all(f["before_ms"] > 0 and f["after_ms"] > 0 for k, f in stages.items() if k != "fuser")
    assert json.loads((tmp_path / "ab.json").read_text())["stages"]["total"] == stages["total"]
    assert sys.modules["labelprop.pipeline"] is labelprop.pipeline  # the copies were swapped out again
    with pytest.raises(SystemExit, match="neither a folder nor a git revision"):
        tool.main(["--before", "no-such-revision-xyz", "--sensor", "none", "--frames", "2", "--warm", "1"])


def test_ab_tool_checks_out_a_git_revision(tmp_path):
    """--before REV: a temporary worktree of this repository at REV, removed afterwards; with
    --workers 2 each pipeline's worker process imports its own copy (the copies' task protocols may
    differ), and none is left running."""
    import subprocess
    from pathlib import Path

    import pytest

    root = Path(__file__).resolve().parents[1]
    if subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True).returncode:
        pytest.skip("not a git checkout: no revision to compare with")
    before = subprocess.run(["git", "-C", str(root), "worktree", "list"], capture_output=True, text=True).stdout
    result = _ab_tool().main(["--before", "HEAD", "--sensor", "none", "--frames", "2", "--warm", "1",
                              "--num-scans", "2", "--workers", "2"])
    assert result["frames_measured"] == 1 and set(result["identical"]) == {"propagated", "fused"}
    import multiprocessing

    assert not multiprocessing.active_children()
    after = subprocess.run(["git", "-C", str(root), "worktree", "list"], capture_output=True, text=True).stdout
    assert after == before  # the temporary worktree is gone


def test_the_machine_check_says_when_the_second_core_was_taken():
    """The one-core check cannot see another tenant on the second core (a run at half the cores
    read the same one-core figure); the both-cores figure can, and the summary says so."""
    from labelprop.bench.geometric import SECOND_CORE_BUSY, calibration_figures, check_line

    free = calibration_figures({"one_core": 30.0, "both_cores": 33.0}, {"one_core": 31.0, "both_cores": 34.0})
    assert free == {"start": 30.0, "end": 31.0, "both_cores_start": 33.0, "both_cores_end": 34.0}
    assert "both cores free" in check_line(free, "frames")
    taken = dict(free, both_cores_end=31.0 * (SECOND_CORE_BUSY + 0.3))
    assert "the second core was busy elsewhere" in check_line(taken, "frames")
    assert "both cores" not in check_line({"start": 30.0, "end": 31.0}, "frames")  # older figures
