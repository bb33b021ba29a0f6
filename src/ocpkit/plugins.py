"""Plugin manager and the registry of everything plugins provide.

A plugin that fails (its entry point raises on import, its hook raises or returns something
other than a dict, or it registers a name another plugin already has) is disabled on its own:
a one-line warning on stderr names it, ``ocpkit plugins`` lists it under ``broken``
(:attr:`Registry.broken`), and everything else keeps working.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import pluggy

from . import hookspecs
from .errors import PluginError

KINDS = (
    "models",
    "components",
    "objectives",
    "constraints",
    "transcriptions",
    "tasks",
    "pipelines",
    "data_readers",
    "guesses",
)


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
    """All registered names per kind (``models``, ``objectives``, …); ``broken``: plugin name →
    why it is disabled."""

    entries: dict[str, dict[str, Entry]] = field(default_factory=lambda: {k: {} for k in KINDS})
    broken: dict[str, str] = field(default_factory=dict)

    def get(self, kind: str, name: str) -> Any:
        try:
            return self.entries[kind][name].factory
        except KeyError:
            known = ", ".join(sorted(self.entries[kind])) or "none"
            what = {"data_readers": "data reader for files", "guesses": "guess builder"}.get(kind, kind[:-1])
            hint = ""
            if self.broken:
                hint = f"; disabled plugins: {', '.join(sorted(self.broken))} (see `ocpkit plugins`)"
            raise PluginError(f"unknown {what} {name!r} (registered: {known}){hint}") from None

    def names(self, kind: str) -> list[str]:
        return sorted(self.entries[kind])


_pm: pluggy.PluginManager | None = None
_registry: Registry | None = None
_dists: dict[str, tuple[str, str]] = {}
#: plugins whose entry point failed to load or register: name → reason
_load_failures: dict[str, str] = {}
_warned: set[tuple[str, str]] = set()


def _reason(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _warn(name: str, reason: str) -> None:
    """One line on stderr per broken plugin and process."""
    if (name, reason) in _warned:
        return
    _warned.add((name, reason))
    print(f"ocpkit: warning: plugin {name!r} is disabled: {reason}", file=sys.stderr, flush=True)


def _load_entry_points(pm: pluggy.PluginManager, group: str = "ocpkit") -> None:
    """Load and register every entry point of ``group``; one that fails is recorded, not raised."""
    for dist in list(metadata.distributions()):
        for ep in dist.entry_points:
            if ep.group != group or pm.has_plugin(ep.name) or pm.is_blocked(ep.name) or ep.name in _load_failures:
                continue
            dname = dist.metadata["name"] if dist.metadata is not None else "?"
            try:
                plugin = ep.load()
                pm.register(plugin, name=ep.name)
            except Exception as e:  # noqa: BLE001 - any failure of third-party code disables only it
                _load_failures[ep.name] = f"entry point {ep.value} ({dname}) failed to load: {_reason(e)}"
                _warn(ep.name, _load_failures[ep.name])
                continue
            _dists[ep.name] = (dname, dist.version)


def get_plugin_manager() -> pluggy.PluginManager:
    """The process-wide plugin manager with every ``ocpkit`` entry point loaded (one that fails
    to import or register is left out and reported, see :attr:`Registry.broken`)."""
    global _pm
    if _pm is None:
        pm = pluggy.PluginManager("ocpkit")
        pm.add_hookspecs(hookspecs)
        from . import commands  # the core's own commands, through the same hook (tox-4 style)

        pm.register(commands, name=INTERNAL)
        _load_entry_points(pm)
        _pm = pm
    return _pm


def register(plugin: Any, name: str | None = None) -> str | None:
    """Register a plugin object (module or class with hookimpls) at run time; returns its name
    (None only when pluggy blocks the plugin and no name was given)."""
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
    """Collect every hook's contributions (cached until plugins change).

    A plugin whose hook raises, returns something other than a dict, or registers a name that
    an earlier plugin has is disabled as a whole (all its contributions are left out) with a
    warning; the others are unaffected.
    """
    global _registry
    if _registry is not None:
        return _registry
    pm = get_plugin_manager()
    reg = Registry()
    reg.broken.update(_load_failures)
    order: list[str] = []
    offered: dict[str, dict[str, dict]] = {}
    for kind in KINDS:
        hook = getattr(pm.hook, f"ocpkit_{kind}")
        for impl in hook.get_hookimpls():
            pname = impl.plugin_name
            if pname not in offered:
                offered[pname] = {}
                order.append(pname)
            if pname in reg.broken:
                continue
            try:
                result = impl.function()
            except Exception as e:  # noqa: BLE001
                reg.broken[pname] = f"hook ocpkit_{kind} raised {_reason(e)}"
                continue
            if not result:
                continue
            if not isinstance(result, dict):
                reg.broken[pname] = f"ocpkit_{kind} must return a dict, got {type(result).__name__}"
                continue
            offered[pname][kind] = result
    for pname in order:
        if pname in reg.broken:
            continue
        clash = [(kind, n) for kind, d in offered[pname].items() for n in d if n in reg.entries[kind]]
        if clash:
            kind, n = clash[0]
            other = reg.entries[kind][n].plugin
            reg.broken[pname] = f"{kind[:-1]} {n!r} registered by both {other} and {pname}"
            continue
        dist, ver = _dists.get(pname, ("(runtime)", ""))
        for kind, d in offered[pname].items():
            for name, factory in d.items():
                reg.entries[kind][str(name)] = Entry(str(name), factory, pname, dist, ver)
    for pname, why in reg.broken.items():
        _warn(pname, why)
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
