"""Third-party components through the ``meshret.plugins`` entry-point group.

A plugin is an installed distribution that declares, in its ``pyproject.toml``::

    [project.entry-points."meshret.plugins"]
    example = "meshret_plugin_example"

The entry point's value is a module; importing it registers components in the registries of
:mod:`meshret.registry` (``SENSOR_LAYOUTS.register(...)``, ``LOSSES.register(...)``, ...). This module
owns the loading: importing it hands loaders to :func:`meshret.registry.on_first_use`, so the first
lookup in a registry imports that registry's built-in component modules (:data:`BUILTIN_MODULES`:
building a network does not import the metrics' torchmetrics), and the first lookup in any registry
loads the plugins (:func:`autoload`) after *all* the built-in modules when any plugin is installed (so
a plugin cannot claim a built-in name); ``import meshret`` imports this module. Each import runs inside
``registry.origin(<distribution name>)``, so ``meshret components`` shows where a component came from.
A value ``module:function`` is also accepted: the module is imported and ``function()`` called.

A plugin that raises on import does not stop meshret: :func:`autoload` issues a
:class:`PluginWarning` naming the entry point, its distribution and the exception, records the failure
in :data:`FAILED`, and goes on with the others. ``MESHRET_NO_PLUGINS=1`` turns autoloading off.

Modules that are not packaged (a ``plugins: [my_module, ...]`` list in a recipe) are imported with
:func:`import_module_plugins`, attributed to ``plugins: <module>``; a module that cannot be imported
there is a :class:`~meshret.errors.ConfigError` (the recipe asked for it).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import warnings
from dataclasses import dataclass, field

from . import registry
from .errors import ConfigError

ENTRY_POINT_GROUP = "meshret.plugins"
DISABLE_ENV = "MESHRET_NO_PLUGINS"
#: The modules whose import registers the built-in components, by the kind of registry they fill.
BUILTIN_MODULES_BY_KIND = {"sensor layout": ("meshret.sensors",), "field": ("meshret.fields",),
                           "encoder": ("meshret.nets",), "discriminator": ("meshret.nets",),
                           "loss": ("meshret.losses",), "dataset": ("meshret.data.library", "meshret.teacher"),
                           "metric": ("meshret.metrics.accumulators", "meshret.metrics.joints")}
#: All of them, in load order.
BUILTIN_MODULES = tuple(dict.fromkeys(m for ms in BUILTIN_MODULES_BY_KIND.values() for m in ms))


class PluginWarning(UserWarning):
    """A plugin failed to load (the rest keep working)."""


@dataclass
class PluginInfo:
    """One plugin: an entry point (``source="entry point"``) or a recipe module (``source="recipe"``)."""

    name: str
    module: str
    origin: str
    distribution: str | None = None
    version: str | None = None
    source: str = "entry point"
    error: str | None = None
    components: list[tuple[str, str]] = field(default_factory=list)  # (kind, name) it registered

    def describe(self) -> str:
        dist = f"{self.distribution} {self.version}".strip() if self.distribution else "no distribution"
        head = f"{self.name} ({dist})" if self.source == "entry point" else self.origin
        return f"{head}: {self.module}"


#: Plugins loaded so far (entry points and recipe modules), in load order.
LOADED: list[PluginInfo] = []
#: Plugins whose import raised (``error`` holds ``ExceptionType: message``).
FAILED: list[PluginInfo] = []
_AUTOLOADED = [False]
_MODULES_DONE: set[str] = set()


def disabled() -> bool:
    """True when ``MESHRET_NO_PLUGINS`` is set to something other than ``''``, ``0``, ``false`` or ``no``."""
    return os.environ.get(DISABLE_ENV, "").strip().lower() not in ("", "0", "false", "no", "off")


def entry_points() -> list:
    """The installed ``meshret.plugins`` entry points, sorted by name (duplicates of one dist dropped)."""
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    seen, out = set(), []
    for ep in sorted(eps, key=lambda e: (e.name, e.value)):
        key = (ep.name, ep.value, _dist_name(ep))
        if key not in seen:
            seen.add(key)
            out.append(ep)
    return out


def _dist_name(ep) -> str | None:
    dist = getattr(ep, "dist", None)
    try:
        return dist.metadata["Name"] if dist is not None else None
    except Exception:  # pragma: no cover - broken metadata
        return getattr(dist, "name", None)


def _dist_version(ep) -> str | None:
    dist = getattr(ep, "dist", None)
    try:
        return dist.version if dist is not None else None
    except Exception:  # pragma: no cover
        return None


def _snapshot() -> dict[str, set[str]]:
    return {kind: set(reg._items) for kind, reg in registry.ALL.items()}


def _new_components(before: dict[str, set[str]]) -> list[tuple[str, str]]:
    return [(kind, n) for kind, reg in registry.ALL.items() for n in sorted(set(reg._items) - before.get(kind, set()))]


def load_entry_point(ep) -> PluginInfo:
    """Import one entry point inside ``registry.origin(<distribution>)``; a failure warns, never raises."""
    dist = _dist_name(ep)
    module = ep.value.split(":", 1)[0].strip()
    info = PluginInfo(name=ep.name, module=ep.value, origin=dist or ep.name, distribution=dist,
                      version=_dist_version(ep))
    before = _snapshot()
    with registry.origin(info.origin):
        try:
            obj = ep.load()
            if getattr(ep, "attr", None) and callable(obj):
                obj()
        except Exception as exc:  # a broken plugin must not take meshret down
            info.error = f"{type(exc).__name__}: {exc}"
            info.components = _new_components(before)
            FAILED.append(info)
            warnings.warn(f"meshret: plugin {ep.name!r} (entry point {ep.value!r} of "
                          f"{dist or 'an unknown distribution'}) failed to load and is skipped: {info.error}",
                          PluginWarning, stacklevel=2)
            return info
    info.components = _new_components(before)
    _MODULES_DONE.add(module)
    LOADED.append(info)
    return info


def autoload() -> None:
    """Import every ``meshret.plugins`` entry point, once (nothing when ``MESHRET_NO_PLUGINS=1``)."""
    if disabled() or _AUTOLOADED[0]:
        return
    _AUTOLOADED[0] = True
    try:
        eps = entry_points()
    except Exception as exc:  # pragma: no cover - broken environment metadata
        warnings.warn(f"meshret: cannot list the {ENTRY_POINT_GROUP!r} entry points: {exc}", PluginWarning)
        return
    for ep in eps:
        load_entry_point(ep)


_ALL_LOADED = [False]


def load_all() -> None:
    """Import the built-in component modules, then the entry-point plugins, once."""
    if _ALL_LOADED[0]:
        return
    _ALL_LOADED[0] = True
    for mod in BUILTIN_MODULES:
        importlib.import_module(mod)
    autoload()


def _load_builtin(kind: str) -> None:
    for mod in BUILTIN_MODULES_BY_KIND[kind]:
        importlib.import_module(mod)


def _load_plugins() -> None:
    """Before the first lookup in any registry: with plugins installed, everything (:func:`load_all`)."""
    if disabled() or _AUTOLOADED[0]:
        return
    try:
        installed = bool(entry_points())
    except Exception:  # pragma: no cover - broken environment metadata: autoload says so
        installed = True
    if installed:
        load_all()


def import_module_plugins(modules) -> list[PluginInfo]:
    """Import a recipe's ``plugins: [module, ...]``, each attributed to ``plugins: <module>``.

    The built-in components and entry-point plugins are loaded first (so a module does not claim
    them). A module that cannot be imported fails with :class:`~meshret.errors.ConfigError`.
    """
    if isinstance(modules, str):
        modules = [modules]
    load_all()
    out = []
    for m in modules or []:
        m = str(m)
        if m in _MODULES_DONE:
            continue
        info = PluginInfo(name=m, module=m, origin=f"plugins: {m}", source="recipe")
        before = _snapshot()
        with registry.origin(info.origin):
            try:
                importlib.import_module(m)
            except ImportError as exc:
                raise ConfigError(f"plugins: cannot import {m!r} ({exc})") from exc
            except Exception as exc:  # noqa: BLE001 - a plugin that raises on import: one line, no traceback
                raise ConfigError(f"plugins: importing {m!r} raised {type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0] if str(exc) else ''}") from exc
        info.components = _new_components(before)
        _MODULES_DONE.add(m)
        LOADED.append(info)
        out.append(info)
    return out


def loaded() -> list[PluginInfo]:
    return list(LOADED)


def failed() -> list[PluginInfo]:
    return list(FAILED)


for _kind in BUILTIN_MODULES_BY_KIND:
    registry.on_first_use(lambda kind=_kind: _load_builtin(kind), kinds=(_kind,))
registry.on_first_use(_load_plugins)
