"""Plugin manager and the registry of everything plugins provide."""
from __future__ import annotations

from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import pluggy

from . import hookspecs
from .errors import PluginError

KINDS = ("models", "components", "objectives", "constraints", "transcriptions", "tasks", "pipelines",
         "data_readers")


#: Name of the core's internal plugin (:mod:`ocpkit.commands`) in the plugin manager.
INTERNAL = "ocpkit.commands"


@dataclass
class Entry:
    name: str
    factory: Any
    plugin: str
    distribution: str
    version: str


@dataclass
class Registry:
    """All registered names per kind (``models``, ``objectives``, …)."""

    entries: dict[str, dict[str, Entry]] = field(default_factory=lambda: {k: {} for k in KINDS})

    def get(self, kind: str, name: str) -> Any:
        try:
            return self.entries[kind][name].factory
        except KeyError:
            known = ", ".join(sorted(self.entries[kind])) or "none"
            what = {"data_readers": "data reader for files"}.get(kind, kind[:-1])
            raise PluginError(f"unknown {what} {name!r} (registered: {known})") from None

    def names(self, kind: str) -> list[str]:
        return sorted(self.entries[kind])


_pm: pluggy.PluginManager | None = None
_registry: Registry | None = None
_dists: dict[str, tuple[str, str]] = {}


def get_plugin_manager() -> pluggy.PluginManager:
    """The process-wide plugin manager with every ``ocpkit`` entry point loaded."""
    global _pm
    if _pm is None:
        pm = pluggy.PluginManager("ocpkit")
        pm.add_hookspecs(hookspecs)
        from . import commands           # the core's own commands, through the same hook (tox-4 style)
        pm.register(commands, name=INTERNAL)
        pm.load_setuptools_entrypoints("ocpkit")
        for plugin, dist in pm.list_plugin_distinfo():
            _dists[pm.get_name(plugin)] = (dist.project_name if hasattr(dist, "project_name") else dist.metadata["name"],
                                           dist.version)
        _pm = pm
    return _pm


def register(plugin: Any, name: str | None = None) -> str:
    """Register a plugin object (module or class with hookimpls) at run time; returns its name."""
    pm = get_plugin_manager()
    assigned = pm.register(plugin, name=name)
    global _registry
    _registry = None
    return assigned if assigned is not None else (name or pm.get_name(plugin))


def unregister(name: str) -> None:
    pm = get_plugin_manager()
    pm.unregister(name=name)
    global _registry
    _registry = None


def registry() -> Registry:
    """Collect every hook's contributions (cached until plugins change)."""
    global _registry
    if _registry is not None:
        return _registry
    pm = get_plugin_manager()
    reg = Registry()
    for kind in KINDS:
        hook = getattr(pm.hook, f"ocpkit_{kind}")
        for impl in hook.get_hookimpls():
            result = impl.function()
            if not result:
                continue
            if not isinstance(result, dict):
                raise PluginError(f"plugin {impl.plugin_name}: ocpkit_{kind} must return a dict, got {type(result).__name__}")
            dist, ver = _dists.get(impl.plugin_name, ("(runtime)", ""))
            for name, factory in result.items():
                if name in reg.entries[kind]:
                    other = reg.entries[kind][name].plugin
                    raise PluginError(f"{kind[:-1]} {name!r} registered by both {other} and {impl.plugin_name}")
                reg.entries[kind][name] = Entry(name, factory, impl.plugin_name, dist, ver)
    _registry = reg
    return reg


def load_model(name: str, **options: Any):
    """Build a registered model by name, e.g. ``load_model("pendulum")``."""
    return registry().get("models", name)(**options)


def make(kind: str, name: str, **options: Any) -> Any:
    """Instantiate a registered objective/constraint/transcription/component by name."""
    factory = registry().get(kind, name)
    try:
        return factory(**options)
    except TypeError as e:
        raise PluginError(f"{kind[:-1]} {name!r}: bad options {sorted(options)}: {e}") from None
