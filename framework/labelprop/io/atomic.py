"""Atomic file writes: a temporary name in the same folder, then one rename into place.

Every file a run writes (predictions, poses, metrics, config, checkpoints, exports) goes
through :func:`atomic_write`: the data is written to ``.<name>.tmp-<pid>-<random>`` beside the
final path, flushed (and fsync'ed when ``durable``), then renamed with :func:`os.replace`, which
is atomic within one filesystem. A reader therefore sees either the previous complete file or
the new complete file, never a truncated one; a failure (disk full, Ctrl-C, kill -9) leaves the
previous file as it was and at most a hidden temporary file, which the next write of the same
folder does not confuse with an output (:func:`is_temporary`).
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
from pathlib import Path
from typing import IO, Any, Dict, Iterator, Union

PathLike = Union[str, "os.PathLike[str]"]

TMP_MARK = ".tmp-"


def temporary_sibling(path: Path) -> Path:
    """A fresh hidden name beside ``path``: ``.<name>.tmp-<pid>-<8 hex>``."""
    return path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}-{secrets.token_hex(4)}")


def is_temporary(path: Path) -> bool:
    """True for a name made by :func:`temporary_sibling` (a write that never completed)."""
    name = Path(path).name
    return name.startswith(".") and TMP_MARK in name


def fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_write(path: PathLike, mode: str = "wb", durable: bool = False) -> Iterator[IO]:
    """Open a temporary sibling of ``path`` for writing; on success rename it to ``path``.

    Args:
        path: the final path; its folder is created when missing.
        mode: ``"wb"`` (bytes) or ``"w"`` (UTF-8 text).
        durable: fsync the file and its folder (checkpoints, metrics: files a later run relies
            on); per-frame predictions skip it, as the rename alone already rules out a
            truncated file at the final path.

    On any exception (``OSError`` such as ENOSPC, ``KeyboardInterrupt``) the temporary file is
    removed and the exception propagates (an ``OSError`` about the temporary file is re-raised naming
    ``path``); ``path`` keeps its previous content.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write: mode must be 'wb' or 'w', got {mode!r}")
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(final)
    try:
        with open(tmp, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
            yield fh
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        os.replace(tmp, final)
    except BaseException as err:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(err, OSError) and err.errno is not None and str(err.filename or "") in ("", str(tmp)):
            raise OSError(err.errno, err.strerror, str(final)) from err  # name the file the user asked for
        raise
    if durable:
        fsync_dir(final.parent)


def write_bytes(path: PathLike, data: bytes, durable: bool = False) -> None:
    """``path.write_bytes(data)``, atomically (see :func:`atomic_write`)."""
    with atomic_write(path, "wb", durable=durable) as fh:
        fh.write(data)


def write_text(path: PathLike, text: str, durable: bool = False) -> None:
    """``path.write_text(text)`` in UTF-8, atomically (see :func:`atomic_write`)."""
    with atomic_write(path, "w", durable=durable) as fh:
        fh.write(text)


def write_json(path: Path, data: Dict[str, Any]) -> None:
    """``data`` as indented JSON, written atomically and durably (metrics.json, bench.json)."""
    write_text(path, json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n", durable=True)


def _json_default(obj: Any) -> Any:
    import numpy as np  # imported here: writing JSON needs no numpy unless the data holds its values

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
