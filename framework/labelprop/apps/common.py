"""What every Hydra app shares: plugin discovery before composition, one-line errors, run-dir files."""

from __future__ import annotations

import _thread
import contextlib
import datetime
import errno
import importlib.resources
import logging
import os
import secrets
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, List, Optional

from labelprop.allocator import keep_freed_memory
from labelprop.apps.preflight import CONFIG_PACKAGE, AppSpec, _ddp_child, guard_run_dir, preflight
from labelprop.errors import LabelpropError, PluginError
from labelprop.io.atomic import write_text as atomic_write_text
from labelprop.registry import KINDS, Registry, unknown_choice_message
from labelprop.training.options import store_train_schema

log = logging.getLogger("labelprop")

RUN_STAMP_VARIABLE = "LABELPROP_RUN_STAMP"


def yaml_presets(kind: str) -> List[str]:
    """Names of the YAML presets shipped in ``conf/<kind>/``."""
    folder = importlib.resources.files(CONFIG_PACKAGE) / kind
    if not folder.is_dir():
        return []
    return sorted(p.name.rsplit(".", 1)[0] for p in folder.iterdir() if p.name.endswith((".yaml", ".yml")))


def check_stage_choices(argv: List[str], registry: Registry) -> None:
    """Reject ``kind=name`` overrides naming no registered implementation or preset, before Hydra runs."""
    for arg in argv:
        if "=" not in arg or arg.startswith("-"):
            continue
        key, _, value = arg.partition("=")
        key = key.lstrip("+~")
        if key not in KINDS or "(" in value or value in ("", "null"):
            continue  # sweeps like glob(*) / choice(...) are Hydra's to expand
        available = sorted(set(registry.names(key)) | set(yaml_presets(key)))
        for name in value.split(","):
            if name not in available:
                raise PluginError(unknown_choice_message(key, name, available, registry.failures))


def fail(message: str, code: int = 2) -> None:
    """Print one error line, no traceback, and exit."""
    sys.stderr.write(f"labelprop: error: {message}\n")
    sys.stderr.flush()
    raise SystemExit(code)


def interrupted(message: str) -> None:
    """Ctrl-C inside a run: print the one line, flush, and leave at once with status 130.

    Not through ``SystemExit``: a helper thread (the overlap threads, torch's pool) may still be inside
    native code when the interrupt lands, and the interpreter's teardown then sometimes ends in a C++
    ``terminate`` (SIGABRT, seen about one Ctrl-C in fourteen). Every output file is already complete or
    absent (atomic writes), so skipping the teardown loses nothing."""
    sys.stderr.write(f"labelprop: error: {message}\n")
    sys.stderr.flush()
    sys.stdout.flush()
    logging.shutdown()
    os._exit(130)


def deliver_interrupts_until_handled(retry_s: float = 1.0) -> Any:
    """Ctrl-C raises KeyboardInterrupt as usual, and again every ``retry_s`` until the app ends.

    CPython drops a KeyboardInterrupt that lands in a finaliser (``__del__``, a weakref callback: numpy
    and shared-memory objects have them), and the run then went on as if Ctrl-C had not been pressed
    (seen once in sixteen interrupts). The handled paths end the process at once (:func:`interrupted`),
    so a repeat only ever reaches a run whose interrupt was lost."""
    if threading.current_thread() is not threading.main_thread():
        return None  # signal handlers can only be set from the main thread (an app run inside another program)

    def repeat() -> None:
        time.sleep(retry_s)
        _thread.interrupt_main()

    def on_sigint(signum, frame) -> None:
        threading.Thread(target=repeat, name="labelprop-interrupt", daemon=True).start()
        raise KeyboardInterrupt

    return signal.signal(signal.SIGINT, on_sigint)  # the handler it replaces, for run_app to restore


def store_configs(registry: Registry) -> None:
    """Store every config node the config tree composes from, before a composition: the stages'
    (:meth:`Registry.store_configs`) and the training settings' schema (``conf/train.yaml``'s first
    default, :func:`labelprop.training.options.store_train_schema`)."""
    registry.store_configs()
    store_train_schema()


def prepare_registry(argv: Optional[List[str]] = None) -> Registry:
    """Discover plugins, store the config nodes (:func:`store_configs`), validate stage choices in ``argv``."""
    try:
        registry = Registry.discover()
        store_configs(registry)
        check_stage_choices(list(sys.argv[1:] if argv is None else argv), registry)
    except LabelpropError as err:
        fail(str(err))
    return registry


def run_app(config_name: str, task: Callable[[Any, Registry], Optional[Dict[str, Any]]],
            spec: Optional[AppSpec] = None) -> None:
    """Run ``task(cfg, registry)`` as the Hydra app ``labelprop-<spec.name>`` on ``conf/<config_name>.yaml``.

    Before Hydra runs: freed memory stays in the process (:func:`labelprop.allocator.keep_freed_memory`),
    plugins are discovered (and their config nodes stored), the overrides are
    composed once and the run dir checked (:func:`labelprop.apps.preflight.preflight`), so a bad
    override or an unusable run dir fails in one line before any folder is made. In the job: an
    earlier run's outputs in the run dir are refused (or removed with ``overwrite=true``), the
    resolved config is written to ``config.yaml``, then the task runs. Every error a user can
    cause ends as one ``labelprop: error: ...`` line and a non-zero exit (:func:`report_errors`);
    ``--debug`` (or ``HYDRA_FULL_ERROR=1``) keeps the traceback.
    """
    spec = spec or AppSpec(config_name)
    debug = strip_debug_flag(sys.argv)
    keep_freed_memory()  # frames reuse their large temporaries instead of faulting them in again
    # the default run dir's name (conf/*.yaml: ${oc.env:LABELPROP_RUN_STAMP}); an environment variable so
    # that a launcher's worker processes (joblib, ...) resolve the sweep dir of this run, not their own
    os.environ[RUN_STAMP_VARIABLE] = make_run_stamp()
    previous = deliver_interrupts_until_handled()
    try:
        _run_app(config_name, task, spec, debug)
    finally:
        if previous is not None:  # an app called in-process (tests, notebooks) leaves Ctrl-C as it found it
            signal.signal(signal.SIGINT, previous)


def _run_app(config_name: str, task: Callable[[Any, Registry], Optional[Dict[str, Any]]], spec: AppSpec,
             debug: bool) -> None:
    try:
        import hydra
        from omegaconf import DictConfig, OmegaConf

        registry = prepare_registry()
        try:
            preflight(config_name, spec, sys.argv[1:], registry)
        except LabelpropError as err:
            fail(str(err))
    except KeyboardInterrupt:
        interrupted("interrupted before the run started; nothing was written")

    def _main(cfg: DictConfig) -> Any:
        out = run_dir()
        with report_errors(spec, out, debug):
            if spec.outputs and not _ddp_child():
                guard_run_dir(out, spec, overwrite=bool(cfg.get("overwrite", False)),
                              resume=spec.resumable and bool(cfg.get("resume", False)))
            atomic_write_text(out / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
            return task(cfg, registry)

    _main.__module__ = f"labelprop.apps.{spec.name}"  # Hydra's job name (the log file is <name>.log)
    main = hydra.main(version_base="1.3", config_path=f"pkg://{CONFIG_PACKAGE}", config_name=config_name)(_main)
    try:
        main()
    except KeyboardInterrupt:  # between jobs of a multirun, or while Hydra sets a job up
        if debug:
            raise
        interrupted("interrupted; every file written so far is complete (see the run dir)")


def strip_debug_flag(argv: List[str]) -> bool:
    """Remove ``--debug`` from ``argv`` (Hydra does not know it); True when given or HYDRA_FULL_ERROR=1."""
    debug = "--debug" in argv
    while "--debug" in argv:
        argv.remove("--debug")
    if debug:
        os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra's own switch for its tracebacks
    return debug or os.environ.get("HYDRA_FULL_ERROR", "") not in ("", "0")


def make_run_stamp() -> str:
    """``YYYY-MM-DD_HH-MM-SS.ffffff-<pid>-<4 hex>``: unique per process start (the default run dir name).

    Two runs started in the same microsecond differ by their pid (unique among live processes on a
    host) and by 16 random bits (processes of several hosts writing one shared folder).
    """
    now = datetime.datetime.now()
    return f"{now:%Y-%m-%d_%H-%M-%S}.{now.microsecond:06d}-{os.getpid()}-{secrets.token_hex(2)}"


@contextlib.contextmanager
def report_errors(spec: AppSpec, out: Path, debug: bool) -> Iterator[None]:
    """Turn what escapes the task into one ``labelprop: error:`` line and an exit status.

    LabelpropError and OSError (permission, disk full, not a directory): status 1; Ctrl-C: 130, with
    what the run dir holds; any other exception (a stage's bug, in this thread or a helper thread
    that re-raised it here): status 1, its type, message and where it was raised. ``debug`` re-raises.
    """
    try:
        yield
    except SystemExit:
        raise
    except BaseException as err:
        if debug:
            raise
        if isinstance(err, KeyboardInterrupt):
            interrupted(f"interrupted (Ctrl-C); {describe_outputs(out, spec)}")
        if isinstance(err, LabelpropError):
            fail(str(err), code=1)
        if isinstance(err, OSError):
            fail(os_error_line(err), code=1)
        fail(f"{type(err).__name__}: {_one_line(str(err))} (raised at {raised_at(err)}); rerun with --debug "
             "(or HYDRA_FULL_ERROR=1) for the traceback", code=1)


def os_error_line(err: OSError) -> str:
    """``<file>: <reason>`` for an I/O error, with what it means for the run's files."""
    where = f"{err.filename}: " if err.filename else ""
    reason = err.strerror or _one_line(str(err)) or type(err).__name__
    line = f"{where}{reason}"
    if err.errno == errno.ENOSPC:
        line += " (disk full); files already at their final paths are complete (each is written under a " \
                "temporary name, then renamed); free space and rerun with overwrite=true"
    elif err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        line += "; check the permissions of that path"
    return line


def raised_at(err: BaseException) -> str:
    """``file.py:line in function`` of the innermost frame of ``err``'s traceback."""
    frames = traceback.extract_tb(err.__traceback__)
    if not frames:
        return "an unknown place"
    last = frames[-1]
    return f"{Path(last.filename).name}:{last.lineno} in {last.name}"


def _one_line(text: str) -> str:
    return " ".join(part.strip() for part in text.strip().splitlines() if part.strip())


def describe_outputs(out: Path, spec: AppSpec) -> str:
    """What a stopped run left in ``out`` (every file there is complete: atomic writes)."""
    out = Path(out)
    parts = []
    labels = sum(1 for _ in (out / "sequences").glob("*/predictions/*.label")) if (out / "sequences").is_dir() else 0
    if labels:
        parts.append(f"{labels} prediction file(s)")
    for name in ("checkpoints/last.ckpt", "checkpoints/best.ckpt", "segmenter_best.pt", "metrics.json", "bench.json"):
        if (out / name).is_file():
            parts.append(name)
    held = ", ".join(parts) if parts else "no outputs yet"
    if spec.resumable and (out / "checkpoints/last.ckpt").is_file():
        then = "continue with resume=true and the same hydra.run.dir"
    else:
        then = "rerun with overwrite=true to redo it"
    return f"{out} holds {held} (each file complete); {then}"


def run_dir() -> Path:
    """The Hydra run (or multirun job) directory."""
    from hydra.core.hydra_config import HydraConfig

    try:
        return Path(HydraConfig.get().runtime.output_dir)
    except ValueError:  # not under Hydra (direct calls from tests)
        return Path(os.getcwd())
