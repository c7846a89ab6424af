"""``labelprop-bench``: run benchmark suites (entry-point group ``labelprop.benchmarks``), write bench.json.

Speed goals are checked here, by figures a person reads, never by timed tests.
A suite is a callable ``run(**options) -> dict`` (given ``out_dir`` when it takes one); plugins add
suites the same way they add stages.
"""

from __future__ import annotations

import importlib.metadata
import inspect
import logging
import platform
import time
from typing import Any, Dict

from omegaconf import DictConfig, OmegaConf

from labelprop.apps.common import run_app, run_dir
from labelprop.apps.preflight import AppSpec
from labelprop.errors import ConfigError
from labelprop.io.atomic import write_json
from labelprop.registry import Registry

log = logging.getLogger("labelprop.bench")
GROUP = "labelprop.benchmarks"


def available_suites() -> Dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in sorted(importlib.metadata.entry_points(group=GROUP), key=lambda e: e.name)}


def bench(cfg: DictConfig, registry: Registry) -> Dict[str, Any]:
    out = run_dir()
    suites = available_suites()
    wanted = list(cfg.suites)
    unknown = [s for s in wanted if s not in suites]
    if unknown:
        raise ConfigError(f"unknown benchmark suite(s) {unknown}; available: {', '.join(suites) or '(none)'}")
    try:
        import torch

        threads = torch.get_num_threads()
    except ImportError:  # pragma: no cover
        threads = None
    result: Dict[str, Any] = {
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "torch_threads": threads},
        "suites": {},
    }
    for name in wanted:
        options = OmegaConf.to_container(cfg.options.get(name, {}), resolve=True) or {}
        log.info("suite %s %s", name, options)
        fn = suites[name].load()
        if "out_dir" in inspect.signature(fn).parameters:
            options["out_dir"] = str(out)
        t0 = time.perf_counter()
        figures = fn(**options)
        figures["suite_seconds"] = time.perf_counter() - t0
        result["suites"][name] = figures
        write_json(out / "bench.json", result)  # after each suite: nothing lost if a later one fails
    log.info("wrote %s", out / "bench.json")
    return result


def main() -> None:
    run_app("bench", bench, AppSpec("bench", outputs=("config.yaml", "bench.json")))


if __name__ == "__main__":
    main()
