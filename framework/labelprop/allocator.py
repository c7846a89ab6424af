"""Keep freed memory in the process instead of handing it back to the kernel every frame (glibc).

A frame allocates and frees the same large temporaries (the network's gathers, the propagator's
candidate arrays, the voxel keys: 1-60 MB each). By default glibc serves blocks above a dynamic
threshold with ``mmap`` and trims the top of the heap when more than twice that is free, so the next
frame faults the same pages in again (what that costs a frame: docs/performance.md, "Whole frame").
:func:`keep_freed_memory` raises both thresholds once per process
(the apps call it before Hydra starts). Memory is still freed to the allocator and reused; the
process's resident size stays near its peak instead of shrinking between frames.

``LABELPROP_MALLOC=default`` leaves glibc as it is. Elsewhere (macOS, musl) this does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys

log = logging.getLogger(__name__)

OPT_OUT = "LABELPROP_MALLOC"
"""Environment variable: ``default`` keeps glibc's own thresholds."""

TRIM_THRESHOLD = 1 << 30
"""Free memory the heap keeps at its top before trimming (bytes)."""

MMAP_THRESHOLD = 32 << 20
"""Blocks from this size on are mapped on their own (bytes): glibc's largest dynamic threshold, so that
blocks above it (rare here) still go straight back to the kernel."""

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
ENVIRONMENT = {"MALLOC_TRIM_THRESHOLD_": str(TRIM_THRESHOLD), "MALLOC_MMAP_THRESHOLD_": str(MMAP_THRESHOLD)}
"""What worker processes (spawned: a fresh interpreter) read at start for the same settings."""


def keep_freed_memory() -> bool:
    """Raise glibc's trim and mmap thresholds in this process, and set :data:`ENVIRONMENT` for the
    processes it spawns (a value the user set is kept). Returns whether the thresholds were set here
    (False: opted out, not glibc, not Linux, or a user's value that is no byte count)."""
    if os.environ.get(OPT_OUT, "").lower() == "default" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
        libc.gnu_get_libc_version  # glibc only: musl has mallopt as a no-op stub
    except (OSError, AttributeError):
        return False
    for name, value in ENVIRONMENT.items():
        os.environ.setdefault(name, value)
    try:
        trim = int(os.environ["MALLOC_TRIM_THRESHOLD_"])
        mmap = int(os.environ["MALLOC_MMAP_THRESHOLD_"])
    except ValueError:  # the user's own value, which glibc itself ignores when it is no number
        log.warning("MALLOC_TRIM_THRESHOLD_ / MALLOC_MMAP_THRESHOLD_ are not byte counts (%r, %r); "
                    "glibc keeps its own thresholds", os.environ["MALLOC_TRIM_THRESHOLD_"],
                    os.environ["MALLOC_MMAP_THRESHOLD_"])
        return False
    ok = bool(mallopt(_M_TRIM_THRESHOLD, ctypes.c_int(min(trim, 2**31 - 1)))) and bool(
        mallopt(_M_MMAP_THRESHOLD, ctypes.c_int(min(mmap, MMAP_THRESHOLD))))
    if not ok:
        log.debug("mallopt refused the thresholds; glibc keeps its own")
    return ok
