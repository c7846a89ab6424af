"""Plugin registry: entry-point discovery, stage registration, config nodes.

Public interface (documented in docs/plugins.md; keep it stable):

* ``@labelprop.register(kind, name)`` tags a class as an implementation of a
  stage ``kind`` (one of :data:`labelprop.stages.STAGE_KINDS`, or ``dataset``).
  Tagging has no side effect on any global table.
* A distribution declares ``[project.entry-points."labelprop.plugins"]
  myname = "my_pkg.my_module"``. :meth:`Registry.discover` imports each entry
  point; a module contributes every tagged class it exposes, a callable entry
  point is called with the registry (``fn(registry)``) and may call
  :meth:`Registry.add` itself.
* :meth:`Registry.store_configs` turns each implementation's ``__init__``
  signature into a structured config (a dataclass with ``_target_``) in
  Hydra's ConfigStore as ``<kind>/<name>``, so ``propagator=my_prop
  propagator.some_arg=3`` works without any YAML in the plugin.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import inspect
import logging
import sys
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Iterable, List, Optional, Tuple

from labelprop.errors import PluginError
from labelprop.stages import BASES, STAGE_KINDS

log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "labelprop.plugins"
KINDS = STAGE_KINDS + ("dataset",)
_TAG = "__labelprop_registration__"


def register(kind: str, name: str) -> Callable[[type], type]:
    """Class decorator: declare ``cls`` as the ``name`` implementation of stage ``kind``.

    The class is picked up when its module is loaded from a ``labelprop.plugins``
    entry point. ``name`` becomes the Hydra choice (``kind=name``).
    """
    if kind not in KINDS:
        raise PluginError(f"cannot register {name!r}: unknown stage kind {kind!r}; kinds are {', '.join(KINDS)}")
    if not name or not name.replace("_", "").replace("-", "").isalnum():
        raise PluginError(f"cannot register {kind} {name!r}: names are letters, digits, '_' and '-'")

    def tag(cls: type) -> type:
        base = BASES.get(kind)
        if base is not None and not (isinstance(cls, type) and issubclass(cls, base)):
            raise PluginError(f"{kind} {name!r}: {cls!r} must subclass labelprop.stages.{base.__name__}")
        existing = list(cls.__dict__.get(_TAG, ()))
        setattr(cls, _TAG, tuple(existing + [(kind, name)]))
        return cls

    return tag


def preset(base: type, kind: str, name: str, class_name: str, doc: str = "", **defaults: Any) -> type:
    """A registered subclass of ``base`` that only changes constructor defaults (a preset, no YAML).

    Assign the result to ``class_name`` in ``base``'s module so that the config
    node's ``_target_`` imports it::

        KPConvSmall = preset(KPConv, "segmenter", "kpconv_small", "KPConvSmall", first_features_dim=32)

    The preset's signature (hence its Hydra config node) shows the new defaults.
    """
    sig = inspect.signature(base.__init__)
    unknown = sorted(set(defaults) - set(sig.parameters))
    if unknown:
        raise PluginError(f"preset {kind} {name!r}: {base.__name__} has no argument(s) {unknown}")
    params = [p.replace(default=defaults[p.name]) if p.name in defaults else p for p in sig.parameters.values()]

    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        bound = new_sig.bind(self, *args, **kwargs)
        bound.apply_defaults()
        base.__init__(*bound.args, **bound.kwargs)

    new_sig = sig.replace(parameters=params)
    __init__.__signature__ = new_sig  # type: ignore[attr-defined]
    __init__.__annotations__ = dict(getattr(base.__init__, "__annotations__", {}))
    __init__.__module__ = base.__module__
    namespace = {"__init__": __init__, "__module__": base.__module__, "__qualname__": class_name,
                 "__doc__": doc or f"``{name}``: {base.__name__} with defaults {defaults}."}
    cls = type(class_name, (base,), namespace)
    return register(kind, name)(cls)


@dataclass(frozen=True)
class Entry:
    """One registered implementation."""

    kind: str
    name: str
    cls: type
    distribution: str
    entry_point: str

    @property
    def target(self) -> str:
        return f"{self.cls.__module__}.{self.cls.__qualname__}"


@dataclass
class Registry:
    """Implementations per stage kind, filled from entry points (or by hand in tests)."""

    entries: Dict[Tuple[str, str], Entry] = field(default_factory=dict)
    failures: List[str] = field(default_factory=list)

    # ----- filling -------------------------------------------------------------------
    def add(self, kind: str, name: str, cls: type, distribution: str = "<local>", entry_point: str = "") -> None:
        """Add one implementation; a different class under a taken name is an error."""
        if kind not in KINDS:
            raise PluginError(f"unknown stage kind {kind!r} for {name!r}; kinds are {', '.join(KINDS)}")
        key = (kind, name)
        old = self.entries.get(key)
        if old is not None and old.cls is not cls:
            raise PluginError(
                f"two plugins claim {kind} {name!r}: {old.target} (from {old.distribution}) and "
                f"{cls.__module__}.{cls.__qualname__} (from {distribution}); uninstall one or rename it"
            )
        if old is None:
            self.entries[key] = Entry(kind, name, cls, distribution, entry_point)

    def add_module(self, module: types.ModuleType, distribution: str = "<local>", entry_point: str = "") -> int:
        """Add every tagged class exposed by ``module``; returns how many."""
        count = 0
        for value in list(vars(module).values()):
            if isinstance(value, type):
                for kind, name in value.__dict__.get(_TAG, ()):
                    self.add(kind, name, value, distribution, entry_point)
                    count += 1
        return count

    @classmethod
    def discover(cls, strict: bool = True) -> "Registry":
        """Load every ``labelprop.plugins`` entry point of the installed distributions.

        Entry points are loaded in sorted order for determinism. A plugin that
        fails to import raises :class:`PluginError` naming it (``strict``) or is
        recorded in :attr:`failures`.
        """
        registry = cls()
        eps = sorted(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: (e.name, e.value))
        seen = set()
        for ep in eps:
            if (ep.name, ep.value) in seen:  # the same distribution visible twice on sys.path
                continue
            seen.add((ep.name, ep.value))
            dist = ep.dist.name if getattr(ep, "dist", None) is not None else "<unknown>"
            try:
                obj = ep.load()
            except Exception as err:  # a broken third-party import must not hide behind a traceback
                msg = (
                    f"plugin {ep.name!r} ({ep.value}, from distribution {dist}) failed to import: "
                    f"{type(err).__name__}: {err}"
                )
                if strict:
                    raise PluginError(msg + "; fix or uninstall it") from None
                registry.failures.append(msg)
                continue
            if isinstance(obj, types.ModuleType):
                registry.add_module(obj, dist, ep.name)
            elif callable(obj):
                obj(registry)
            else:
                raise PluginError(f"plugin {ep.name!r} ({ep.value}) is neither a module nor a callable")
        return registry

    # ----- queries ----------------------------------------------------------------------
    def names(self, kind: str) -> List[str]:
        return sorted(name for k, name in self.entries if k == kind)

    def get(self, kind: str, name: str) -> Entry:
        entry = self.entries.get((kind, name))
        if entry is None:
            raise PluginError(unknown_choice_message(kind, name, self.names(kind), self.failures))
        return entry

    def __iter__(self) -> Iterable[Entry]:
        return iter(sorted(self.entries.values(), key=lambda e: (KINDS.index(e.kind), e.name)))

    # ----- Hydra ----------------------------------------------------------------------
    def store_configs(self) -> None:
        """Put one structured config per implementation into Hydra's ConfigStore."""
        from hydra.core.config_store import ConfigStore

        store = ConfigStore.instance()
        for entry in self:
            store.store(group=entry.kind, name=entry.name, node=config_node(entry.cls), provider=entry.distribution)


def unknown_choice_message(kind: str, name: str, available: List[str], failures: Iterable[str] = ()) -> str:
    msg = f"unknown {kind} {name!r}; available {kind} choices: {', '.join(available) or '(none)'}"
    failures = list(failures)
    if failures:
        msg += f" (and {len(failures)} plugin(s) failed to import: {'; '.join(failures)})"
    return msg


# ---------------------------------------------------------------------------------------
# Structured configs from constructor signatures
# ---------------------------------------------------------------------------------------
_SIMPLE = (int, float, bool, str)


def _config_type(hint: Any) -> Any:
    """Map a Python type hint onto one OmegaConf can validate, else ``Any``."""
    if hint in _SIMPLE:
        return hint
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            inner = _config_type(rest[0])
            return Optional[inner] if inner is not Any else Any
        return Any
    if origin in (list, List, tuple, Tuple) and args:
        inner = args[0]
        if inner in _SIMPLE and (origin in (list, List) or all(a in (inner, Ellipsis) for a in args)):
            return List[inner]
        return Any
    return Any


def config_node(cls: type) -> type:
    """A dataclass type describing ``cls(**kwargs)``: one field per ``__init__`` parameter.

    Parameters with defaults keep them; required ones become ``???`` (Hydra's
    MISSING) so that a run without them fails at composition. ``_target_`` lets
    ``hydra.utils.instantiate`` build the class.
    """
    sig = inspect.signature(cls.__init__)
    try:
        hints = typing.get_type_hints(cls.__init__, vars(sys.modules[cls.__init__.__module__]))
    except Exception:  # names imported locally: retry with typing's names, else untyped fields
        try:
            module = sys.modules.get(cls.__module__)
            hints = typing.get_type_hints(cls.__init__, vars(module) if module else None, dict(vars(typing)))
        except Exception:
            hints = {}
    fields: List[Tuple[str, Any, Any]] = [("_target_", str, dataclasses.field(default=f"{cls.__module__}.{cls.__qualname__}"))]
    for pname, param in list(sig.parameters.items())[1:]:
        if param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
            continue
        ctype = _config_type(hints.get(pname, Any))
        default = param.default
        if default is inspect.Parameter.empty:
            spec = dataclasses.field(default="???")
        elif isinstance(default, (list, tuple, dict)):
            spec = dataclasses.field(default_factory=(lambda d=default: type(d)(d) if not isinstance(d, tuple) else list(d)))
        else:
            if default is None and ctype is not Any and typing.get_origin(ctype) is not typing.Union:
                ctype = Optional[ctype]
            spec = dataclasses.field(default=default)
        fields.append((pname, ctype, spec))
    return dataclasses.make_dataclass(f"{cls.__name__}Config", fields)


def build(entry_or_cfg: Any, **overrides: Any) -> Any:
    """Instantiate a stage from its config node (``_target_`` + kwargs)."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate
    from omegaconf.errors import MissingMandatoryValue

    from labelprop.errors import ConfigError, LabelpropError

    try:
        return instantiate(entry_or_cfg, **overrides, _convert_="all")
    except InstantiationException as err:
        cause = err.__cause__
        if isinstance(cause, LabelpropError):  # the stage's own message, not Hydra's wrapper
            raise cause from None
        raise ConfigError(f"{err}".strip().splitlines()[0] + (f": {cause}" if cause else "")) from None
    except MissingMandatoryValue as err:
        key = getattr(err, "full_key", None) or str(err)
        raise ConfigError(f"missing value for {key}; set it on the command line, e.g. {key}=...") from None
