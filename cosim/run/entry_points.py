"""Python entry points named in a scenario (``package.module:function``): imported with the scenario's
folder searched first; and the installed plugins (the entry-point group ``dcukf.plugins``). Importing runs the
module's code: scenarios and plugins are code, run only those you trust."""

from __future__ import annotations

import importlib
import importlib.metadata
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

from dcukf.cosim.errors import CosimError, ScenarioError
from dcukf.errors import unknown

#: the entry-point group of installed plugins: each entry names a module (imported) or a ``module:function``
#: (imported and called with no arguments) that registers estimator kinds, process models, link models, ...
PLUGIN_GROUP = "dcukf.plugins"
_LOADED: dict[str, str] = {}  # entry-point name -> value, of those loaded in this process


def load_installed_plugins() -> tuple[str, ...]:
    """Load every entry point of the group ``dcukf.plugins`` not loaded yet in this process (what
    ``resolve`` and ``dcukf estimators`` call first); returns the names of all loaded so far. A plugin that
    fails to import or register raises ``CosimError`` naming it."""
    for ep in importlib.metadata.entry_points(group=PLUGIN_GROUP):
        if _LOADED.get(ep.name) == ep.value:
            continue
        try:
            obj = ep.load()
            if callable(obj) and not isinstance(obj, ModuleType):
                obj()
        except Exception as exc:
            raise CosimError(
                f"plugin '{ep.name}' = '{ep.value}' (entry-point group {PLUGIN_GROUP}) failed to "
                f"load: {type(exc).__name__}: {exc}"
            ) from None
        _LOADED[ep.name] = ep.value
    return tuple(_LOADED)


def import_scenario_module(mod_name: str, base_dir: Path | None, key: str) -> ModuleType:
    """Import module ``mod_name`` with the scenario's folder searched first. Errors name ``key``."""
    added = False
    if base_dir is not None and str(base_dir) not in sys.path:
        sys.path.insert(0, str(base_dir))
        added = True
    try:
        try:
            mod = importlib.import_module(mod_name)
        except ImportError as exc:
            raise ScenarioError(
                f"cannot import module '{mod_name}' ({exc}); it must be importable or lie in the scenario's folder",
                key=key,
            ) from None
    finally:
        if added:
            sys.path.remove(str(base_dir))
    return mod


def resolve_entry_point(spec: str, base_dir: Path | None, key: str) -> Callable:
    """Import ``package.module:function``; the scenario's folder is searched first. Errors name ``key``."""
    if spec.count(":") != 1 or not all(spec.split(":")):
        raise ScenarioError(f"expected an entry point 'package.module:function', got {spec!r}", key=key)
    mod_name, func = spec.split(":")
    mod = import_scenario_module(mod_name, base_dir, key)
    obj = mod
    for part in func.split("."):
        if not hasattr(obj, part):
            names = [n for n in dir(mod) if callable(getattr(mod, n, None)) and not n.startswith("_")]
            raise ScenarioError(unknown(func, names, f"function in module '{mod_name}'"), key=key)
        obj = getattr(obj, part)
    if not callable(obj):
        raise ScenarioError(f"'{spec}' is not callable", key=key)
    return obj
