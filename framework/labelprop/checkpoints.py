"""Segmenter checkpoints: weights plus the metadata that must match the config.

A checkpoint is untrusted input: it is read with ``torch.load(weights_only=True)``,
which unpickles tensors and plain containers only. A file saved by
``labelprop-train`` is a dict::

    {"format": "labelprop-segmenter/1", "backbone": "kpconv", "num_classes": 19,
     "label_set": "semantickitti", "features": "occupancy", "geometry": {"first_subsampling_dl": 0.06, ...},
     "hparams": {...}, "state_dict": {...}}

Lightning ``.ckpt`` files (``state_dict`` under ``network.`` prefixes plus
``labelprop`` metadata in the checkpoint dict) load the same way.
"""

from __future__ import annotations

import math
import pickle
from pathlib import Path
from typing import Any, Dict

import torch

from labelprop.errors import ConfigError
from labelprop.io.atomic import atomic_write

FORMAT = "labelprop-segmenter/1"


def segmenter_metadata(segmenter: Any) -> Dict[str, Any]:
    from labelprop.registry import _TAG

    tags = [name for kind, name in getattr(type(segmenter), _TAG, ()) if kind == "segmenter"]
    ctx = segmenter.context
    return {
        "format": FORMAT,
        "backbone": tags[0] if tags else type(segmenter).__name__,
        "num_classes": ctx.label_set.num_classes if ctx else None,
        "label_set": ctx.label_set.name if ctx else None,
        "features": getattr(segmenter, "features", None),
        "geometry": segmenter.geometry() if hasattr(segmenter, "geometry") else {},
    }


def save_segmenter_weights(segmenter: Any, path: Path, extra: Dict[str, Any] | None = None) -> None:
    """Write the labelprop-format weights file atomically and durably (see :mod:`labelprop.io.atomic`)."""
    payload = segmenter_metadata(segmenter)
    payload["state_dict"] = {k: v.detach().cpu() for k, v in segmenter.network.state_dict().items()}
    payload["extra"] = dict(extra or {})
    with atomic_write(path, "wb", durable=True) as fh:
        torch.save(payload, fh)


_ZIP_MAGIC = b"PK\x03\x04"  # torch.save's default (zip) format
_PICKLE_PROTOCOL = b"\x80"  # torch.save's legacy format starts with a pickle protocol marker


def read_checkpoint(path: Path) -> Dict[str, Any]:
    """The dict saved in a checkpoint, read with ``weights_only=True``; ConfigError for anything else.

    A file that torch did not write, a truncated one, one holding objects other than tensors and plain
    containers, and one that is not a dict are each refused with one line that says so (never advising
    ``weights_only=False``, which would run the file's code).
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint {path} does not exist")
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as err:
        raise ConfigError(f"checkpoint {path}: cannot read it ({err.strerror or err})") from None
    if not (head.startswith(_ZIP_MAGIC) or head.startswith(_PICKLE_PROTOCOL)):
        raise ConfigError(f"{path} is not a checkpoint (not a file written by torch.save, as labelprop-train's "
                          ".pt and .ckpt files are)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        if "weights only" in str(err).lower() or "weights_only" in str(err):
            raise ConfigError(f"checkpoint {path} cannot be loaded safely: it holds objects other than tensors and "
                              "plain containers, and labelprop never unpickles code; use a checkpoint written "
                              "by labelprop-train") from None
        raise ConfigError(f"{path} is not a readable checkpoint ({_first_line(err)})") from None
    except Exception as err:  # a truncated or corrupted archive
        raise ConfigError(f"{path} is not a readable checkpoint (truncated or corrupted: {_first_line(err)})") from None
    if not isinstance(ckpt, dict):
        raise ConfigError(f"{path} is not a checkpoint: it holds a {type(ckpt).__name__}, not a dict of weights")
    return ckpt


def _first_line(err: BaseException) -> str:
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return lines[0].split(". ")[0].rstrip(".") if lines else type(err).__name__


def load_segmenter_weights(segmenter: Any, path: Path) -> Dict[str, Any]:
    """Load weights into ``segmenter.network`` after checking backbone, class count, label set, features."""
    ckpt = read_checkpoint(path)
    meta = ckpt.get("labelprop", ckpt)
    expected = segmenter_metadata(segmenter)
    for key in ("backbone", "num_classes", "label_set", "features"):
        got = meta.get(key)
        if got is not None and expected.get(key) is not None and got != expected[key]:
            if key == "features" and _dropout_allows(meta, got, expected[key]):
                continue
            raise ConfigError(
                f"checkpoint {path} was made with {key}={got!r} but the config has {key}={expected[key]!r}; "
                "change the config or pick a matching checkpoint"
            )
    _check_geometry(path, meta.get("geometry") or {}, expected["geometry"])
    state = ckpt.get("state_dict")
    if state is None:
        raise ConfigError(f"checkpoint {path} holds no state_dict")
    if any(k.startswith("network.") for k in state):
        state = {k[len("network."):]: v for k, v in state.items() if k.startswith("network.")}
    try:
        missing, unexpected = segmenter.network.load_state_dict(state, strict=False)
    except RuntimeError as err:  # shape mismatches: a network of another size
        first = str(err).strip().splitlines()
        raise ConfigError(
            f"checkpoint {path} does not fit this network ({first[-1].strip() if first else err}); "
            "check the backbone's size settings"
        ) from None
    if missing or unexpected:
        raise ConfigError(
            f"checkpoint {path} does not fit this network: missing {sorted(missing)[:5]}, "
            f"unexpected {sorted(unexpected)[:5]}; check the backbone's size settings"
        )
    return meta


def _check_geometry(path: Path, got: Dict[str, Any], expected: Dict[str, float]) -> None:
    """A grid size or radius other than the training one fits every tensor yet gives meaningless
    scores: refuse it. Checkpoints written before the geometry was recorded are not checked."""
    for key, value in expected.items():
        if key in got and not math.isclose(float(got[key]), value, rel_tol=1e-6):
            raise ConfigError(
                f"checkpoint {path} was trained with segmenter.{key}={float(got[key]):g} but the config has "
                f"{value:g}; set segmenter.{key}={float(got[key]):g} or pick a checkpoint trained at {value:g}"
            )


def _dropout_allows(meta: Dict[str, Any], got: str, wanted: str) -> bool:
    """A ``reflectivity=dropout`` checkpoint (trained on ``intensity``, half the samples with occupancy in its
    place) also runs with ``features=occupancy``: on a sensor other than the training one (docs/training.md)."""
    extra = meta.get("extra") if isinstance(meta.get("extra"), dict) else {}
    mode = meta.get("reflectivity", extra.get("reflectivity"))
    return mode == "dropout" and got == "intensity" and wanted == "occupancy"
