"""labelprop-bench runs every installed suite and writes bench.json (tiny sizes: a smoke run, not a timing)."""

import json

from conftest import run_cli


def test_bench_writes_every_suite(tmp_path):
    run = tmp_path / "bench"
    res = run_cli([
        "labelprop-bench", f"hydra.run.dir={run}",
        "options.geometric={frames: 3, memory_frames: 4, baseline_frames: 1}",
        "options.kpconv={num_clusters: 2, points_per_cluster: 300, variants: [kpconv_small], repeats: 1, backward: false}",
        "options.srunet={num_voxels: 3000, compare_spconv: false, repeats: 1, network_repeats: 1}",
    ], timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    bench = json.loads((run / "bench.json").read_text())
    assert set(bench["suites"]) == {"geometric", "kpconv", "srunet"}
    for figures in bench["suites"].values():
        assert figures["suite_seconds"] > 0
    geo = bench["suites"]["geometric"]
    assert geo["source"] == "simulator:hdl64" and geo["frames_measured"] == 1  # 3 frames: the last (window of 2)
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
    # and the picture of what dominates, beside the figures
    from labelprop.viz import read_png

    picture = read_png(run / "geometric.png")
    assert picture.ndim == 3 and picture.shape[2] == 3 and picture.shape[0] > 200
    assert (picture != 255).any()  # not a blank image


def test_unknown_suite_is_one_line(tmp_path):
    res = run_cli(["labelprop-bench", "suites=[nope]", f"hydra.run.dir={tmp_path}"])
    assert res.returncode == 1
    assert "unknown benchmark suite(s) ['nope']; available: geometric, kpconv, srunet" in res.stderr
