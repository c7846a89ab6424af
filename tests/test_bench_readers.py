"""tools/bench_readers.py: every reader it knows is timed on its files and the figures land in the JSON."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pyarrow", reason="the Waymo rows need pyarrow (labelprop[waymo])")
TOOL = Path(__file__).resolve().parents[1] / "tools" / "bench_readers.py"


@pytest.mark.slow
def test_written_formats_are_timed_and_reported(tmp_path):
    """Without real files (an empty --real) the readers of written files still run: Waymo's three
    settings, SemanticPOSS, ParisLuco3D; the real-file readers are skipped, not failed."""
    out = tmp_path / "readers.json"
    res = subprocess.run([sys.executable, str(TOOL), "--real", str(tmp_path / "none"), "--repeats", "1",
                          "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    saved = json.loads(out.read_text())
    results = saved["readers"]
    assert set(results) == {"waymo", "waymo, no de-skew", "waymo, both returns", "semanticposs", "parisluco3d"}
    assert len(saved["load_average_after"]) == 3
    assert "| `waymo, both returns` |" in res.stderr  # the markdown table, one row per reader
    for row in results.values():
        assert row["ms_per_scan"] > 0 and row["ms_per_scan"] <= row["ms_per_scan_median"]
        assert row["scans_per_s"] == pytest.approx(1000 / row["ms_per_scan"])
    # the same files: one return has the same points with or without de-skew, both returns twice as many
    single = results["waymo"]["points_per_scan"]
    assert results["waymo, no de-skew"]["points_per_scan"] == single
    assert results["waymo, both returns"]["points_per_scan"] == pytest.approx(2 * single, rel=0.01)
    assert results["parisluco3d"]["points_per_scan"] == 70_000
