"""Helpers shared by the readers (quaternions, extras, raw arrays) and the dataset tests' fixture label sets."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Dict, Optional, Sequence

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from labelprop.datasets.common import frame_window, quaternion_matrix, read_array, require_extra
from labelprop.errors import ConfigError, DataError
from labelprop.labelsets import load_label_set


def label_set_yaml(path: Path, mapping: Dict[int, Optional[str]], dynamic: Sequence[str] = ()) -> str:
    """Write a small label set (raw id -> class name or None) for a reader test; returns its path.

    The readers' shipped sets come with the label-set YAMLs; these fixtures check that a reader maps
    its raw ids through whatever set it is given.
    """
    classes = list(dict.fromkeys(v for v in mapping.values() if v is not None))
    lines = [f"name: {path.stem}", f"classes: [{', '.join(classes)}]", f"dynamic: [{', '.join(dynamic)}]",
             "learning_map:"] + [f"  {k}: {'null' if v is None else v}" for k, v in mapping.items()]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_label_set_yaml_loads(tmp_path):
    ls = load_label_set(label_set_yaml(tmp_path / "x.yaml", {0: None, 3: "car", 5: "road", 6: "car"}, ["car"]))
    assert ls.classes == ("car", "road") and ls.dynamic == ("car",)
    assert ls.to_train(np.array([0, 3, 5, 6, 9])).tolist() == [-1, 0, 1, 0, -1]


def test_quaternion_matrix_matches_scipy():
    rng = np.random.default_rng(0)
    for q in rng.normal(size=(20, 4)):
        w, x, y, z = q
        expected = Rotation.from_quat([x, y, z, w]).as_matrix()          # scipy: scalar last
        np.testing.assert_allclose(quaternion_matrix([w, x, y, z]), expected, atol=1e-12)


def test_frame_window():
    assert frame_window([1, 2, 3, 4], 1, 2) == [2, 3]
    assert frame_window([1, 2, 3, 4], 2, -1) == [3, 4]


def test_missing_extra_names_the_pip_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ConfigError, match=r"dataset=x needs the Python package 'pandas': pip install 'labelprop\[x\]'"):
        require_extra("pandas", "x", "x")
    assert require_extra("json", "x", "x").dumps([1]) == "[1]"


def test_read_array_sizes(tmp_path):
    path = tmp_path / "a.bin"
    np.arange(10, dtype=np.float32).tofile(path)
    assert read_array(path, np.float32, 5, "points").shape == (2, 5)
    with pytest.raises(DataError, match="not a multiple of 16"):
        read_array(path, np.float32, 4, "points")
    with pytest.raises(DataError, match="cannot read labels"):
        read_array(tmp_path / "none.bin", np.uint8, 1, "labels")


FILE_READERS = ("semantickitti", "semantickitti32", "nuscenes", "waymo", "semanticposs", "parisluco3d", "pandaset")


def _file_readers():
    """The registered dataset readers that read a dataset's files (a ``root``), with their config fields."""
    from labelprop.registry import Registry, config_node

    registry = Registry.discover()
    fields = {n: {f.name for f in dataclasses.fields(config_node(registry.get("dataset", n).cls))}
              for n in registry.names("dataset")}
    return {n: f for n, f in fields.items() if "root" in f}


def test_every_reader_is_a_registered_dataset_with_a_config():
    readers = _file_readers()
    assert set(FILE_READERS) <= set(readers)
    for name, fields in readers.items():
        assert {"_target_", "root", "label_set"} <= fields, name


def test_docs_have_a_section_per_dataset_reader():
    text = (Path(__file__).resolve().parents[1] / "docs" / "datasets.md").read_text()
    missing = [n for n in _file_readers() if f"(`{n}`)\n" not in text]
    assert not missing, f"docs/datasets.md has no '## ... (`name`)' section for {missing}"


def test_transform_columns_is_the_homogeneous_product():
    from labelprop.datasets.common import transform_columns

    rng = np.random.default_rng(2)
    m = np.eye(4)
    m[:3, :3] = Rotation.random(random_state=1).as_matrix()
    m[:3, 3] = [1.0, -2.0, 3.0]
    pts = rng.normal(size=(20, 3))
    expected = (np.c_[pts, np.ones(20)] @ m.T)[:, :3]
    np.testing.assert_allclose(np.stack(transform_columns(m, *pts.T), axis=1), expected, atol=1e-12)
    # float32 entries keep float32 columns in float32 (float32 rounding: ~1e-6 relative)
    single = transform_columns(m, *pts.astype(np.float32).T, dtype=np.float32)
    assert all(c.dtype == np.float32 for c in single)
    np.testing.assert_allclose(np.stack(single, axis=1), expected, atol=1e-5)
