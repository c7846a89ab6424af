"""labelprop.workers: spawned worker processes running module-level tasks on shared numpy arrays."""

import numpy as np
import pytest

from labelprop.workers import SharedArrays, WorkerError, WorkerPool


def scaled_sum(arrays, state, part, parts, factor):
    """Task: part p sums its share of ``x`` times ``factor`` into ``out[p]``; counts its calls."""
    state["calls"] = state.get("calls", 0) + 1
    x = arrays["x"]
    arrays["out"][part] = x[part::parts].sum() * factor
    return state["calls"]


def failing(arrays, state, part, parts):
    raise ValueError(f"part {part} cannot")


def test_pool_runs_parts_on_shared_arrays_and_follows_replaced_segments():
    shared = SharedArrays()
    pool = WorkerPool(2)
    try:
        for size, factor in ((1000, 2.0), (1000, 3.0), (50_000, 1.0)):  # the last one outgrows the segment
            x = shared.put("x", np.arange(size, dtype=np.float64))
            out = shared.array("out", (3,), np.float64)
            out[:] = 0
            pending = pool.run(scaled_sum, shared, 3, factor=factor)
            scaled_sum(shared.views(), {}, 0, 3, factor)  # the owner's part
            calls = pending.wait()
            np.testing.assert_allclose(out, [x[p::3].sum() * factor for p in range(3)])
        assert calls == [3, 3]  # each worker kept its state between tasks
        import sys

        if sys.platform.startswith("linux"):  # their CPU time, which the owner's process_time() misses
            assert pool.cpu_seconds() > 0
        with pytest.raises(WorkerError, match="part 1 cannot"):  # the worker's traceback comes back
            pool.run(failing, shared, 2).wait()
        np.testing.assert_allclose(pool.run(scaled_sum, shared, 2, factor=1.0).wait(), [4])  # still usable
        # the owner's part raises: the workers' answers are collected on the way out, so the next run's
        # answers are its own
        with pytest.raises(KeyError):
            with pool.run(scaled_sum, shared, 3, factor=1.0):
                raise KeyError("owner part")
        assert pool.run(scaled_sum, shared, 3, factor=1.0).wait() == [6, 5]  # not the stale [5, 4]
        with pytest.raises(ValueError, match="3 workers"):
            pool.run(scaled_sum, shared, 4, factor=1.0)
    finally:
        procs = list(pool._procs)
        pool.close()
        shared.close()
    assert len(procs) == 2 and not any(pr.is_alive() for pr in procs)
    with pytest.raises(ValueError):
        WorkerPool(0)


def test_replaced_and_closed_segments_leave_no_shared_memory_behind():
    """A segment replaced by a larger one while a view of it is alive, and every segment on close(),
    are unlinked (nothing left under /dev/shm)."""
    import os

    if not os.path.isdir("/dev/shm"):
        pytest.skip("no /dev/shm on this system")
    shared = SharedArrays()
    small = shared.array("a", (10,), np.float64)  # kept alive across the replacement
    small[:] = 7.0
    names = {shared.spec()["a"][0]}
    shared.array("a", (10_000_000,), np.float64)  # larger than the headroom: a new segment
    names.add(shared.spec()["a"][0])
    assert len(names) == 2
    assert small.sum() == 70.0  # the replaced segment stays mapped until close(): its views still read
    assert (set(os.listdir("/dev/shm")) & {n.lstrip("/") for n in names}) == {shared.spec()["a"][0].lstrip("/")}
    del small
    shared.close()
    left = {n.lstrip("/") for n in names} & set(os.listdir("/dev/shm"))
    assert not left


def test_in_thread_returns_the_value_and_raises_the_error_of_its_function():
    from labelprop.workers import InThread

    assert InThread(lambda: sum(range(10))).result() == 45

    def broken():
        raise KeyError("half failed")

    with pytest.raises(KeyError, match="half failed"):
        InThread(broken).result()
