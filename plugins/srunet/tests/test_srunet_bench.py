"""The benchmark runs without spconv (the comparison is skipped with a message)."""

from __future__ import annotations

import importlib.util

from labelprop_srunet.bench import benchmark_voxels, run


def test_benchmark_voxels_are_exact_and_unique() -> None:
    v = benchmark_voxels(3000)
    assert v.shape == (3000, 4) and int(v.min()) >= 0
    assert len(set(map(tuple, v.tolist()))) == 3000


def test_bench_runs_and_reports() -> None:
    r = run(num_voxels=1500, repeats=1, network_repeats=1)
    assert r["setup"]["voxels"] == 1500
    for key in ("layer_32", "layer_64", "network"):
        assert r[key]["torch"]["min_ms"] > 0
    assert r["network"]["params"] == 21_696_147
    if importlib.util.find_spec("spconv") is None:
        assert "ModuleNotFoundError" in r["spconv"] and "spconv" not in r["layer_32"]
    else:
        assert r["network"]["max_abs_diff"] < 1e-3
