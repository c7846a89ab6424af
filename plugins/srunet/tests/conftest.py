"""Test settings for the srunet plugin."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def one_intra_op_thread():
    """Run each test with one torch thread, restored afterwards.

    The sparse layers issue many small ops; on a shared 2-core machine with other
    jobs running, OpenMP barriers of a 2-thread pool made a training step ~30x
    slower (6 s vs 0.2 s measured), so the tests pin one thread.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
