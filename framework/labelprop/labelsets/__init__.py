"""Label sets as data: class names, raw-id maps, dynamic classes, colours.

A label set is a YAML file, either shipped in this package
(``labelprop/labelsets/<name>.yaml``) or given by path; no code per set.

Two kinds share one schema (docs/labelsets.md):

* a *native* set (``semantickitti``, ``nuscenes``, ``waymo``, ...): the
  training classes of one dataset, ``learning_map`` from its raw ids, the
  ``dynamic`` and ``static`` classes named explicitly, ``write_ids``;
* a *cross-dataset* set (``sk-ps``, ``ns-w``, ``lidog-sk-ns``, ...): the common
  classes of a source-trained model evaluated on a target dataset.
  ``source`` and ``target`` name the two native sets, ``source_map`` sends
  every source training class (by name) to a common class or null, and
  ``target_map`` sends every raw id of the target to a common class or null.
  Its ``learning_map`` is the ``target_map``, so :meth:`LabelSet.to_train`
  turns target raw ids into common ids, and :meth:`LabelSet.from_source`
  turns source predictions into common ids.

A native set may also be *derived from a pair* (``from_pair: sk-ps``): its classes, ``dynamic``,
``static``, colours and ``learning_map`` are the pair's (the learning map is the pair's
``target_map``), so it reads the pair's target raw ids straight into the common classes. It is how
a model is trained and scored on one dataset in a pair's coarse classes (``pandaset-sk-ps``:
PandaSet in the 8 SK∩PS classes). ``raw_ids`` names the native set whose raw ids a set reads.
"""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np
import yaml


@dataclass(frozen=True)
class LabelSet:
    """A set of training classes and how raw dataset ids map onto them.

    Attributes:
        name: label-set name (e.g. ``semantickitti``).
        classes: training class names; the position is the training id.
        dynamic: names of the movable classes (never propagated).
        learning_map: raw id -> training id (-1 ignored).
        write_ids: training id -> raw id written in prediction files.
        colors: ``(C, 3)`` uint8 RGB palette.
        static: names of the classes that propagate (the complement of
            ``dynamic`` when the file does not list them).
        source: for a cross-dataset set, the native set the model was trained in.
        target: for a cross-dataset set, the native set of the evaluated dataset.
        source_map: for a cross-dataset set, source training id -> class id (-1: none).
        derived_from: for a native set derived from a pair (``from_pair``), that pair's name.
        reads: the native set whose raw ids ``learning_map`` reads, when not this set itself
            (a cross-dataset set's ``target``, a derived set's pair's ``target``); see :attr:`raw_ids`.
    """

    name: str
    classes: Tuple[str, ...]
    dynamic: Tuple[str, ...]
    learning_map: Dict[int, int]
    write_ids: Dict[int, int]
    colors: np.ndarray
    static: Tuple[str, ...] = ()
    source: Optional[str] = None
    target: Optional[str] = None
    source_map: Dict[int, int] = field(default_factory=dict)
    derived_from: Optional[str] = None
    reads: Optional[str] = None

    @property
    def raw_ids(self) -> str:
        """Name of the native set whose raw ids this set maps: two sets with the same ``raw_ids`` can
        read the same dataset's files (``pandaset`` and ``pandaset-sk-ps`` both read PandaSet's)."""
        return self.reads or self.target or self.name

    @property
    def num_classes(self) -> int:
        return len(self.classes)

    @property
    def dynamic_ids(self) -> np.ndarray:
        """``(K_d,)`` int64 training ids of the dynamic classes."""
        return np.array([self.classes.index(c) for c in self.dynamic], dtype=np.int64)

    @property
    def is_dynamic(self) -> np.ndarray:
        """``(C + 1,)`` bool lookup by training id: True for dynamic ids; the extra last entry is False,
        so ``is_dynamic[-1]`` (an ignored or unknown label) reads "not dynamic", never the last class."""
        table = np.zeros(self.num_classes + 1, dtype=bool)
        table[self.dynamic_ids] = True
        return table

    def to_train(self, raw_semantic: np.ndarray) -> np.ndarray:
        """Raw semantic ids (any int array) -> int64 training ids; unknown raw ids -> -1."""
        raw = np.asarray(raw_semantic, dtype=np.int64)
        size = max(int(raw.max(initial=0)), max(self.learning_map)) + 1
        lut = np.full(size, -1, dtype=np.int64)
        for k, v in self.learning_map.items():
            lut[k] = v
        return lut[raw]

    @property
    def is_cross_dataset(self) -> bool:
        return self.source is not None

    def from_source(self, source_ids: np.ndarray) -> np.ndarray:
        """Source training ids (-1 allowed) -> int64 ids of this set; a source class with no common class -> -1."""
        if not self.is_cross_dataset:
            raise ValueError(f"label set {self.name!r} has no 'source': it is not a cross-dataset set")
        lut = np.full(max(self.source_map, default=-1) + 2, -1, dtype=np.int64)  # slot 0 is -1 -> -1
        for k, v in self.source_map.items():
            lut[k + 1] = v
        return lut[np.asarray(source_ids, dtype=np.int64) + 1]

    def to_raw(self, train_ids: np.ndarray) -> np.ndarray:
        """Training ids (-1 allowed) -> uint32 raw semantic ids for writing."""
        lut = np.zeros(self.num_classes + 1, dtype=np.uint32)  # slot 0 is -1 -> raw 0
        for k, v in self.write_ids.items():
            lut[k + 1] = v
        return lut[np.asarray(train_ids, dtype=np.int64) + 1]


def _parse(data: dict, origin: str) -> LabelSet:
    try:
        data = _with_pair(data)
        classes: List[str] = list(data["classes"])
        if len(set(classes)) != len(classes):
            raise ValueError(f"'classes' lists a name twice: {classes}")
        index = {c: i for i, c in enumerate(classes)}

        def cid(name: str) -> int:
            if name not in index:
                raise ValueError(f"class {name!r} is not in 'classes' {classes}")
            return index[name]

        source = data.get("source")
        target = data.get("target")
        if (source is None) != (target is None):
            raise ValueError("a cross-dataset label set names both 'source' and 'target'")
        source_map: Dict[int, int] = {}
        if source is not None:
            if "learning_map" in data:
                raise ValueError("a cross-dataset label set gives 'target_map', not 'learning_map'")
            if str(data["name"]) in (str(source), str(target)):
                raise ValueError("'source' and 'target' name native label sets, not this set")
            src_set = load_label_set(str(source))
            tgt_set = load_label_set(str(target))
            if src_set.is_cross_dataset or tgt_set.is_cross_dataset:
                raise ValueError(f"'source' and 'target' must be native label sets: {source}, {target}")
            names = dict(data["source_map"])
            missing = [c for c in src_set.classes if c not in names]
            extra = [c for c in names if c not in src_set.classes]
            if missing or extra:
                raise ValueError(f"'source_map' must list every {source} class exactly: missing {missing}, "
                                 f"not {source} classes {extra}")
            source_map = {src_set.classes.index(k): (-1 if v is None else cid(v)) for k, v in names.items()}
            raw_map = data["target_map"]
            missing_ids = sorted(set(tgt_set.learning_map) - {int(k) for k in raw_map})
            if missing_ids:
                raise ValueError(f"'target_map' must list every {target} raw id: missing {missing_ids}")
        else:
            raw_map = data["learning_map"]
        learning_map = {int(k): (-1 if v is None else cid(v)) for k, v in raw_map.items()}
        write_ids = {cid(k): int(v) for k, v in data.get("write_ids", {}).items()}
        dynamic = tuple(data.get("dynamic", []))
        for name in dynamic:
            cid(name)
        if "static" in data:
            static = tuple(data["static"])
            for name in static:
                cid(name)
            both = sorted(set(static) & set(dynamic))
            neither = [c for c in classes if c not in static and c not in dynamic]
            if both or neither:
                raise ValueError(f"'static' and 'dynamic' must split 'classes': in both {both}, in neither {neither}")
        else:
            static = tuple(c for c in classes if c not in dynamic)
        palette = data.get("colors", {})
        colors = np.array(
            [palette.get(c, [(37 * i) % 255, (91 * i) % 255, (173 * i) % 255]) for i, c in enumerate(classes)],
            dtype=np.uint8,
        )
        return LabelSet(str(data["name"]), tuple(classes), dynamic, learning_map, write_ids, colors,
                        static=static, source=None if source is None else str(source),
                        target=None if target is None else str(target), source_map=source_map,
                        derived_from=data.get("from_pair"), reads=data.get("reads"))
    except (KeyError, ValueError, TypeError) as err:
        raise ValueError(f"label set {origin}: {err}") from None


def _with_pair(data: dict) -> dict:
    """``data`` with the pair's classes, dynamic/static split, colours and target map filled in when it
    names ``from_pair`` (a native set derived from a cross-dataset set); ``data`` itself otherwise."""
    pair_name = data.get("from_pair")
    if pair_name is None:
        return data
    clash = sorted({"source", "target", "source_map", "target_map", "learning_map"} & set(data))
    if clash:
        raise ValueError(f"a set derived with 'from_pair' takes its classes and raw-id map from the pair; drop {clash}")
    pair = load_label_set(str(pair_name))
    if not pair.is_cross_dataset:
        raise ValueError(f"'from_pair: {pair_name}' must name a cross-dataset set (<source>-<target>)")
    merged = {"classes": list(pair.classes), "dynamic": list(pair.dynamic), "static": list(pair.static),
              "colors": {c: [int(v) for v in pair.colors[i]] for i, c in enumerate(pair.classes)}, **data}
    if merged["classes"] != list(pair.classes):
        raise ValueError(f"'classes' of a set derived from {pair_name} must be the pair's {list(pair.classes)}")
    merged["learning_map"] = {k: (None if v < 0 else pair.classes[v]) for k, v in pair.learning_map.items()}
    merged["reads"] = pair.target
    return merged


def _read_yaml(text: str) -> dict:
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))  # the C parser when built


def available_label_sets() -> List[str]:
    root = importlib.resources.files(__name__)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def load_label_set(name_or_path: str) -> LabelSet:
    """Load a shipped label set by name, or a YAML file by path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.exists():
        return _parse(_read_yaml(path.read_text()), str(path))
    resource = importlib.resources.files(__name__) / f"{name_or_path}.yaml"
    if not resource.is_file():
        raise ValueError(
            f"unknown label set {name_or_path!r}: available {available_label_sets()} or a path to a .yaml file"
        )
    return _parse(_read_yaml(resource.read_text()), name_or_path)
