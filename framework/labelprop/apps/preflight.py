"""Checks an app makes before Hydra creates anything: the overrides compose, stage keys exist, the run
dir can be used; and the guard that refuses to mix a new run's outputs with an earlier run's.

Hydra reports a bad override in several lines (and hints at ``+key=value``, which composes and then
fails inside the run, after the run dir was made). :func:`check_composition` composes the config
once with Hydra's compose API, turns each of Hydra's errors into one line that keeps its content,
and checks every stage node's keys against the stage's constructor, so such a failure happens
before any folder is made.
"""

from __future__ import annotations

import inspect
import logging
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from labelprop.errors import ConfigError
from labelprop.io.atomic import is_temporary
from labelprop.registry import KINDS, Registry

CONFIG_PACKAGE = "labelprop.conf"
"""The package holding the Hydra config tree (``conf/``, shipped as ``labelprop.conf``)."""

log = logging.getLogger("labelprop")

HYDRA_FLAGS_WITHOUT_RUN = ("-h", "--help", "--hydra-help", "-c", "--cfg", "-i", "--info", "-sc",
                           "--shell-completion", "-p", "--package")
"""Flags that make Hydra print something instead of running the task (no preflight then)."""

_HYDRA_ARGS_WITH_VALUE = ("-cp", "--config-path", "-cn", "--config-name", "-cd", "--config-dir")
_CONTROL_KEYS = ("_target_", "_partial_", "_recursive_", "_convert_", "_args_")


@dataclass(frozen=True)
class AppSpec:
    """What an app writes into its run dir, for the guard and the interrupt message.

    Attributes:
        name: the short name (``infer``): Hydra's job name, so the log is ``infer.log``.
        outputs: run-dir entries (files or folders) that belong to a run; an existing run dir holding
            any of them is refused unless ``overwrite=true`` (or ``resume=true`` where ``resumable``).
        resumable: the app continues an interrupted run with ``resume=true`` (train).
    """

    name: str
    outputs: Tuple[str, ...] = ()
    resumable: bool = False

    @property
    def program(self) -> str:
        return f"labelprop-{self.name}"


@dataclass
class CommandLine:
    """The parts of ``argv`` the preflight needs."""

    overrides: List[str] = field(default_factory=list)
    multirun: bool = False
    runs: bool = True  # False for --help, --cfg ... (Hydra prints and exits) and for another config


def parse_command_line(argv: Sequence[str]) -> CommandLine:
    cmd = CommandLine()
    skip = False
    for arg in argv:
        if skip:
            skip = False
            continue
        if arg in ("-m", "--multirun"):
            cmd.multirun = True
        elif arg in HYDRA_FLAGS_WITHOUT_RUN or arg.startswith(("--cfg=", "--package=", "--info=")):
            cmd.runs = False
        elif arg in _HYDRA_ARGS_WITH_VALUE or arg.startswith(tuple(f"{a}=" for a in _HYDRA_ARGS_WITH_VALUE)):
            skip = "=" not in arg
            cmd.runs = False  # another config than the app's: Hydra alone composes it
        elif arg.startswith("-"):
            continue
        else:
            cmd.overrides.append(arg)
    return cmd


# --------------------------------------------------------------------------------------------- errors
def hydra_error_line(err: BaseException, overrides: Sequence[str] = ()) -> str:
    """One line with the content of a Hydra/OmegaConf composition error (no ``+key`` hint)."""
    text = str(err)
    cause = err.__cause__
    match = re.match(r"Could not override '([^']+)'", text)
    if match and cause is not None:
        key = match.group(1)
        given = next((o for o in overrides if o.lstrip("~+").split("=", 1)[0] == key), key)
        return f"unknown key {key} (in {given!r}): {_first_line(cause)}"
    match = re.match(r"Error merging override (.+)", text)
    if match and cause is not None:
        return f"{match.group(1)}: {_first_line(cause)}"
    match = re.match(r"Error parsing override '(.*)'", text)
    lines = _meaningful_lines(text)
    if match:
        return f"cannot parse override {match.group(1)!r}: " + "; ".join(lines[1:])
    if type(err).__name__ == "OverrideParseException":
        return "cannot parse the overrides: " + "; ".join(lines)
    line = "; ".join(lines)
    if cause is not None and _first_line(cause) not in line:
        line += f": {_first_line(cause)}"
    return line


def _first_line(err: BaseException) -> str:
    lines = _meaningful_lines(str(err))
    return lines[0] if lines else type(err).__name__


def _meaningful_lines(text: str) -> List[str]:
    """Hydra's lines without the search-path listing and OmegaConf's ``full_key``/``object_type`` lines."""
    out: List[str] = []
    listing: List[str] = []
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("full_key:", "object_type=", "reference_type=")):
            continue
        if line.startswith("Config search path"):
            break
        if raw.startswith("\t") and out:  # Hydra lists choices one per tab-indented line
            listing.append(line)
            continue
        if listing:
            out[-1] += " " + ", ".join(listing)
            listing = []
        out.append(line)
    if listing and out:
        out[-1] += " " + ", ".join(listing)
    return out


# ---------------------------------------------------------------------------------------- composition
def _first_combination(overrides: Sequence[str]) -> List[List[str]]:
    """Override lists to compose for a multirun: each sweep value once, beside the first of the others."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(list(overrides))
    values: List[List[str]] = []
    for text, ov in zip(overrides, parsed):
        if ov.is_sweep_override():
            key = ov.get_key_element()
            values.append([f"{key}={v}" for v in ov.sweep_string_iterator()] or [text])
        else:
            values.append([text])
    first = [v[0] for v in values]
    combos = [first]
    for i, vals in enumerate(values):
        for v in vals[1:]:
            combos.append(first[:i] + [v] + first[i + 1:])
    return combos[:64]


def check_composition(config_name: str, spec: AppSpec, cmd: CommandLine, registry: Registry) -> Any:
    """Compose the config (each sweep value once in a multirun) as Hydra will; ConfigError in one line.

    Returns the composed config of the first combination, with its ``hydra`` node.
    """
    from hydra import compose, initialize_config_module
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    first = None
    with initialize_config_module(config_module=CONFIG_PACKAGE, version_base="1.3", job_name=spec.name):
        try:
            combos = _first_combination(cmd.overrides) if cmd.multirun else [list(cmd.overrides)]
        except (HydraException, OmegaConfBaseException) as err:
            raise ConfigError(hydra_error_line(err, cmd.overrides)) from None
        for overrides in combos:
            try:
                cfg = compose(config_name, overrides=overrides, return_hydra_config=True)
            except (HydraException, OmegaConfBaseException) as err:
                raise ConfigError(hydra_error_line(err, overrides) + _keys_hint(err, config_name, overrides)) from None
            check_stage_keys(cfg, registry)
            first = first if first is not None else cfg
    return first


def _keys_hint(err: BaseException, config_name: str, overrides: Sequence[str]) -> str:
    """``; <node> keys: a, b, c`` for an unknown key, from the config composed without that override."""
    from hydra import compose
    from omegaconf import DictConfig, OmegaConf

    match = re.match(r"Could not override '([^']+)'", str(err))
    if not match or "." not in match.group(1):
        return ""
    key = match.group(1)
    rest = [o for o in overrides if o.lstrip("~+").split("=", 1)[0] != key]
    try:
        node = OmegaConf.select(compose(config_name, overrides=rest), key.rsplit(".", 1)[0])
    except Exception:  # another override is bad too: Hydra reports it on the next run
        return ""
    if not isinstance(node, DictConfig):
        return ""
    keys = [k for k in node.keys() if k not in _CONTROL_KEYS]
    return f"; {key.rsplit('.', 1)[0]} keys: {', '.join(map(str, keys))}" if keys else ""


def check_stage_keys(cfg: Any, registry: Registry) -> None:
    """Every key of a stage node (``+clusterer.nope=1`` included) must be an argument of its class."""
    from hydra.utils import get_class
    from omegaconf import DictConfig

    for kind in tuple(KINDS) + ("dataset",):
        node = cfg.get(kind)
        if not isinstance(node, DictConfig) or "_target_" not in node:
            continue
        target = str(node["_target_"])
        try:
            cls = get_class(target)
        except Exception:  # an import error is reported by instantiation with its own message
            continue
        params = inspect.signature(cls.__init__).parameters
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            continue
        known = [p for p in params if p != "self"]
        unknown = [str(k) for k in node.keys() if k not in _CONTROL_KEYS and k not in known]
        if unknown:
            raise ConfigError(f"{kind}.{unknown[0]}: {cls.__name__} ({target}) takes no argument {unknown[0]!r}; "
                              f"its arguments: {', '.join(known) or '(none)'}")


# ------------------------------------------------------------------------------------------- run dirs
def check_run_dir(path: Path, setting: str = "hydra.run.dir") -> None:
    """``path`` is (or can be made) a writable folder; ConfigError naming ``setting`` otherwise.

    Creates the folder (Hydra would next), then creates and removes a probe file in it.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{setting}={path} is a file, not a folder; choose another {setting}")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".labelprop-probe-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        where = f" ({err.filename})" if err.filename and str(err.filename) != str(path) else ""
        raise ConfigError(f"{setting}={path}: cannot write there: {err.strerror or err}{where}; "
                          f"choose a writable {setting}") from None


def existing_outputs(folder: Path, spec: AppSpec) -> List[str]:
    """The run-dir entries of ``spec.outputs`` present in ``folder`` (hidden temporary files excluded)."""
    folder = Path(folder)
    return [name for name in spec.outputs if (folder / name).exists() and not is_temporary(folder / name)]


def guard_run_dir(folder: Path, spec: AppSpec, overwrite: bool, resume: bool) -> None:
    """Refuse a run dir that holds an earlier run's outputs; with ``overwrite`` remove them first.

    ``resume`` (resumable apps) keeps them: the run continues where it stopped. A ``config.yaml``
    alone (a run that failed before writing any output) does not count: the new run replaces it.
    """
    if resume and overwrite:
        raise ConfigError("resume=true and overwrite=true contradict each other; choose one")
    found = existing_outputs(folder, spec)
    if resume or not [name for name in found if name != "config.yaml"]:
        return  # nothing, or only the config of a run that failed before writing anything: replaced
    if not overwrite:
        options = "add resume=true to continue it or overwrite=true to replace it" if spec.resumable else \
            "add overwrite=true to replace it"
        raise ConfigError(f"run dir {folder} already holds a run ({', '.join(found)}); {options}, "
                          "or choose another hydra.run.dir")
    for name in found:
        target = Path(folder) / name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        else:
            target.unlink()
    log.info("overwrite=true: removed the earlier run's %s from %s", ", ".join(found), folder)


def planned_run_dir(cfg: Any, multirun: bool) -> Tuple[Optional[Path], str]:
    """The folder Hydra will create (the sweep dir in a multirun) and the setting that names it."""
    from omegaconf import OmegaConf

    key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    try:
        value = OmegaConf.select(cfg, key)
    except Exception:  # an interpolation only Hydra's job can resolve
        return None, key
    return (Path(str(value)) if value else None), key


def preflight(config_name: str, spec: AppSpec, argv: Sequence[str], registry: Registry) -> Dict[str, Any]:
    """Everything checked before Hydra runs; returns ``{"run_dir": Path|None}``. Raises ConfigError."""
    cmd = parse_command_line(argv)
    if not cmd.runs:
        return {"run_dir": None}
    cfg = check_composition(config_name, spec, cmd, registry)
    folder, key = planned_run_dir(cfg, cmd.multirun)
    if folder is not None:
        overwrite = bool(cfg.get("overwrite", False))
        resume = bool(cfg.get("resume", False)) and spec.resumable
        if not cmd.multirun and spec.outputs and not _ddp_child() and folder.is_dir() and not overwrite:
            # refused before Hydra writes its .hydra/ and log into the earlier run (the job removes
            # the outputs when overwrite=true)
            guard_run_dir(folder, spec, overwrite=False, resume=resume)
        check_run_dir(folder, key)
    return {"run_dir": folder}


def _ddp_child() -> bool:
    """A process Lightning started for another local rank: it shares the run dir of rank 0."""
    return os.environ.get("LOCAL_RANK", "0") not in ("", "0")
