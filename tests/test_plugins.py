"""The plugin interface: a throwaway third-party distribution is discovered and selected by override."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from labelprop import register
from labelprop.errors import PluginError
from labelprop.registry import Registry, config_node
from labelprop.stages import STAGE_KINDS, Segmenter

from conftest import run_cli, run_in_process

PLUGIN_SOURCE = '''
import numpy as np
import labelprop
from labelprop.stages import Segmenter
from labelprop.types import SegmentationScores


@labelprop.register("segmenter", "constant_class")
class ConstantClass(Segmenter):
    """Predicts one class everywhere (a throwaway third-party segmenter)."""

    def __init__(self, label: str = "road", confidence: float = 1.0) -> None:
        self.label = label
        self.confidence = confidence

    def segment(self, batch):
        ls = self.context.label_set
        scores = np.zeros((len(batch), ls.num_classes), np.float32)
        scores[:, ls.classes.index(self.label)] = self.confidence
        return SegmentationScores(scores)
'''


def make_distribution(site: Path, name: str, module: str, source: str, entry: str) -> Path:
    """Write ``module.py`` and a ``*.dist-info`` whose entry_points.txt declares ``entry``."""
    site.mkdir(parents=True, exist_ok=True)
    (site / f"{module}.py").write_text(textwrap.dedent(source))
    info = site / f"{name.replace('-', '_')}-0.1.dist-info"  # dist-info names use underscores
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[labelprop.plugins]\n{entry}\n")
    return site


def test_discovers_builtin_stages():
    registry = Registry.discover()
    assert "poses" in registry.names("odometry")
    assert "ground_truth" in registry.names("segmenter")
    assert "network_override" in registry.names("fuser")
    assert registry.get("segmenter", "ground_truth").distribution == "labelprop"


def test_throwaway_plugin_discovered_and_selected_by_override(tmp_path, tiny_sequence, monkeypatch, capsys):
    site = make_distribution(tmp_path / "site", "throwaway-plugin", "throwaway_plugin", PLUGIN_SOURCE,
                             "constant = throwaway_plugin")
    monkeypatch.syspath_prepend(str(site))
    registry = Registry.discover()
    entry = registry.get("segmenter", "constant_class")
    assert entry.distribution == "throwaway-plugin"
    out = run_cli(["labelprop-plugins"], env={"PYTHONPATH": str(site)})
    assert out.returncode == 0, out.stderr
    assert "constant_class  throwaway-plugin" in out.stdout
    for kind in STAGE_KINDS:
        assert f"{kind}:" in out.stdout

    # the run selects it with labelprop-infer's main in this process, where the site is on sys.path too
    # (the listing above is the console script's own discovery)
    run = tmp_path / "run"
    res = run_in_process(
        ["labelprop-infer", f"dataset.root={tiny_sequence}", "pipeline=single_scan", "segmenter=constant_class",
         "segmenter.label=building", f"hydra.run.dir={run}", "progress=false"], monkeypatch, capsys,
    )
    assert res.returncode == 0, res.stderr
    metrics = json.loads((run / "metrics.json").read_text())
    # everything predicted "building": only the wall (a quarter of the points) is right
    assert metrics["iou"]["building"] == pytest.approx(25.0, abs=0.01)
    assert metrics["iou"]["road"] == 0.0
    assert "segmenter:\n  _target_: throwaway_plugin.ConstantClass\n  label: building" in (run / "config.yaml").read_text()


def test_broken_plugin_is_one_line(tmp_path, tiny_sequence):
    site = make_distribution(tmp_path / "site", "broken-plugin", "broken_plugin", "import not_a_module\n",
                             "broken = broken_plugin")
    res = run_cli(["labelprop-infer", f"dataset.root={tiny_sequence}"], env={"PYTHONPATH": str(site)})
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "plugin 'broken' (broken_plugin, from distribution broken-plugin) failed to import" in lines[0]
    assert "ModuleNotFoundError" in lines[0] and "Traceback" not in res.stderr


def test_two_plugins_claiming_one_name_is_one_line(tmp_path, tiny_sequence):
    src = PLUGIN_SOURCE.replace("ConstantClass", "Other")
    site = make_distribution(tmp_path / "site", "plugin-a", "plugin_a", PLUGIN_SOURCE, "a = plugin_a")
    make_distribution(site, "plugin-b", "plugin_b", src, "b = plugin_b")
    res = run_cli(["labelprop-plugins"], env={"PYTHONPATH": str(site)})
    assert res.returncode == 2
    line = res.stderr.strip()
    assert "\n" not in line
    assert "two plugins claim segmenter 'constant_class'" in line and "plugin-a" in line and "plugin-b" in line


def test_unknown_choice_is_one_line_with_choices(tiny_sequence, monkeypatch, capsys):
    res = run_in_process(["labelprop-infer", f"dataset.root={tiny_sequence}", "segmenter=nope"], monkeypatch, capsys)
    assert res.returncode == 2
    line = res.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert "unknown segmenter 'nope'; available segmenter choices:" in line and "ground_truth" in line


def test_register_rejects_bad_kind_and_non_stage():
    with pytest.raises(PluginError, match="unknown stage kind 'propagatr'"):
        register("propagatr", "x")
    with pytest.raises(PluginError, match="must subclass labelprop.stages.Segmenter"):
        register("segmenter", "x")(object)


def test_config_node_from_signature():
    from typing import List, Optional

    class Thing(Segmenter):
        def __init__(self, a: int, b: float = 0.5, c: Optional[str] = None, d: List[int] = (1, 2), e=3):
            pass

        def segment(self, batch):
            raise NotImplementedError

    import dataclasses

    node = config_node(Thing)
    fields = {f.name: f for f in dataclasses.fields(node)}
    assert list(fields) == ["_target_", "a", "b", "c", "d", "e"]
    inst = node()
    assert inst.a == "???" and inst.b == 0.5 and inst.c is None and inst.d == [1, 2] and inst.e == 3
    assert fields["b"].type is float


def test_preset_changes_only_defaults():
    import dataclasses
    import sys
    import types

    from labelprop.registry import preset

    module = types.ModuleType("preset_demo_module")
    sys.modules["preset_demo_module"] = module
    try:
        class Base(Segmenter):
            def __init__(self, width: int = 128, depth: int = 4, name: str = "x") -> None:
                self.width, self.depth, self.name = width, depth, name

            def segment(self, batch):
                raise NotImplementedError

        Base.__module__ = module.__name__
        Base.__init__.__module__ = module.__name__
        module.Base = Base
        small = preset(Base, "segmenter", "base_small", "BaseSmall", width=32)
        module.BaseSmall = small
        assert small().width == 32 and small().depth == 4 and small(width=8).width == 8
        assert small(16, 2).depth == 2
        node = config_node(small)()
        assert node._target_ == "preset_demo_module.BaseSmall" and node.width == 32 and node.depth == 4
        assert {f.name: f.type for f in dataclasses.fields(node)}["width"] is int
        registry = Registry()
        registry.add_module(module, "demo-dist")
        assert registry.get("segmenter", "base_small").cls is small
        with pytest.raises(PluginError, match=r"preset segmenter 'bad': Base has no argument\(s\) \['widht'\]"):
            preset(Base, "segmenter", "bad", "Bad", widht=3)
    finally:
        del sys.modules["preset_demo_module"]
