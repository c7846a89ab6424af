"""glibc's thresholds: raised for this process and its spawned workers, unless the user opts out."""

from __future__ import annotations

import ctypes.util
import subprocess
import sys

import pytest

from labelprop import allocator

GLIBC = sys.platform.startswith("linux") and bool(ctypes.util.find_library("c"))


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt exists on Linux only")
def test_thresholds_are_set_and_handed_to_spawned_processes(monkeypatch):
    for name in allocator.ENVIRONMENT:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.delenv(allocator.OPT_OUT, raising=False)
    assert allocator.keep_freed_memory()
    for name, value in allocator.ENVIRONMENT.items():
        assert allocator.os.environ[name] == value
    # a spawned interpreter sees them (the propagator's workers are spawned)
    out = subprocess.run([sys.executable, "-c", "import os; print(os.environ.get('MALLOC_TRIM_THRESHOLD_'))"],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == str(allocator.TRIM_THRESHOLD)


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt exists on Linux only")
def test_a_users_own_value_is_kept(monkeypatch):
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "12345678")
    monkeypatch.delenv(allocator.OPT_OUT, raising=False)
    assert allocator.keep_freed_memory()
    assert allocator.os.environ["MALLOC_TRIM_THRESHOLD_"] == "12345678"


def test_opting_out_changes_nothing(monkeypatch):
    monkeypatch.setenv(allocator.OPT_OUT, "default")
    for name in allocator.ENVIRONMENT:
        monkeypatch.delenv(name, raising=False)
    assert not allocator.keep_freed_memory()
    assert not any(name in allocator.os.environ for name in allocator.ENVIRONMENT)


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt exists on Linux only")
def test_a_users_value_that_is_no_number_leaves_glibc_alone(monkeypatch, caplog):
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "lots")
    monkeypatch.delenv(allocator.OPT_OUT, raising=False)
    assert not allocator.keep_freed_memory()
    assert "not byte counts" in caplog.text
