"""Registries of swappable components (sensor layouts, fields, encoders, losses, ...).

A registry maps a name to a factory (class or function). Components are built from config nodes
``{type: NAME, **kwargs}``; an unknown name or keyword fails with a :class:`~meshret.errors.ConfigError`
that gives the key path and the near-miss names. Each registration remembers where it came from
(``built-in`` or the plugin that added it), for ``meshret components``.

The registry knows nothing of where components come from: a loader added with
:func:`on_first_use` runs once, before the first lookup in any registry or in the registries of the
kinds it names (:mod:`meshret.plugins` adds one per kind that imports that kind's built-in component
modules, and one that loads the entry-point plugins).
"""

from __future__ import annotations

import difflib
import inspect
import sys
from typing import Any, Callable

from .errors import ConfigError

_CURRENT_ORIGIN = ["built-in"]


def near_misses(name: str, options) -> str:
    close = difflib.get_close_matches(str(name), list(options), n=3, cutoff=0.5)
    return f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""


class Registry:
    """Name -> factory for one kind of component."""

    def __init__(self, kind: str):
        self.kind = kind
        self._items: dict[str, Callable] = {}
        self._origin: dict[str, str] = {}

    def register(self, name: str | None = None, *, override: bool = False):
        """Decorator: ``@LAYOUTS.register("paper")`` (the name defaults to the object's ``__name__``)."""

        def deco(obj):
            key = name or obj.__name__
            if key in self._items and not override and self._items[key] is not obj:
                raise ConfigError(f"{self.kind} {key!r} is already registered (from {self._origin[key]})")
            self._items[key] = obj
            self._origin[key] = _CURRENT_ORIGIN[-1]
            return obj

        return deco

    def get(self, name: str, *, path: str = "type") -> Callable:
        _first_use(self.kind)
        if name not in self._items:
            raise ConfigError(
                f"{path}: unknown {self.kind} {name!r}{near_misses(name, self._items)} "
                f"(registered: {', '.join(sorted(self._items))})"
            )
        return self._items[name]

    def origin(self, name: str) -> str:
        return self._origin[name]

    def names(self) -> list[str]:
        _first_use(self.kind)
        return sorted(self._items)

    def __contains__(self, name: str) -> bool:
        _first_use(self.kind)
        return name in self._items

    def build(self, node: Any, *, path: str = "", **extra) -> Any:
        """Build a component from ``{type: NAME, **kwargs}`` (a dict or DictConfig) or a bare name.

        ``extra`` keyword arguments are passed along (for values computed at build time).
        """
        if node is None:
            raise ConfigError(f"{path or self.kind}: expected a {self.kind} node {{type: NAME, ...}}, got nothing")
        if isinstance(node, str):
            node = {"type": node}
        node = _to_plain(node)
        if not isinstance(node, dict) or "type" not in node:
            raise ConfigError(f"{path or self.kind}: a {self.kind} node needs a 'type' key, got {node!r}")
        kwargs = {k: v for k, v in node.items() if k != "type"}
        factory = self.get(node["type"], path=f"{path}.type" if path else "type")
        check_kwargs(factory, {**kwargs, **extra}, path or self.kind)
        return factory(**kwargs, **extra)


def check_kwargs(factory: Callable, kwargs: dict, path: str) -> None:
    """Fail on keyword arguments the factory does not take, naming the key path and near misses."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return
    params = sig.parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    accepted = [n for n, p in params.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    for key in kwargs:
        if key not in accepted:
            raise ConfigError(
                f"{path}.{key}: unknown key for {getattr(factory, '__name__', factory)}{near_misses(key, accepted)} "
                f"(accepted: {', '.join(accepted)})"
            )


def _to_plain(node):
    # a DictConfig exists only once omegaconf is imported: a plain dict costs no omegaconf import
    oc = sys.modules.get("omegaconf")
    if oc is not None and isinstance(node, (oc.DictConfig, oc.ListConfig)):
        return oc.OmegaConf.to_container(node, resolve=True)
    return node


_LOADERS: list[tuple[Callable[[], None], frozenset | None]] = []
_USED: set[str] = set()  # the kinds of the registries looked up so far
_RUN: set[int] = set()  # the loaders that ran (by their index in _LOADERS)


def on_first_use(loader: Callable[[], None], kinds=None) -> Callable[[], None]:
    """Run ``loader()`` once before the first lookup in a registry of one of ``kinds`` (registry kinds such
    as ``"metric"``; None: any registry), at once if such a lookup has happened.

    Per-kind loaders keep a command from importing what it never looks up (the metrics' torchmetrics,
    the losses) just because it builds a network."""
    _LOADERS.append((loader, None if kinds is None else frozenset(kinds)))
    if _USED and (kinds is None or _USED & set(kinds)):
        _run(len(_LOADERS) - 1)
    return loader


def _run(i: int) -> None:
    if i not in _RUN:
        _RUN.add(i)
        _LOADERS[i][0]()


def _first_use(kind: str | None = None) -> None:
    if kind in _USED:
        return
    if kind is not None:
        _USED.add(kind)
    for i, (_, kinds) in enumerate(list(_LOADERS)):
        if kinds is None or kind is None or kind in kinds:
            _run(i)


class origin:
    """Context manager: registrations inside are attributed to ``name`` (a plugin package)."""

    def __init__(self, name: str):
        self.name = name

    def __enter__(self):
        _CURRENT_ORIGIN.append(self.name)

    def __exit__(self, *exc):
        _CURRENT_ORIGIN.pop()


SENSOR_LAYOUTS = Registry("sensor layout")
FIELDS = Registry("field")
ENCODERS = Registry("encoder")
LOSSES = Registry("loss")
DISCRIMINATORS = Registry("discriminator")
DATASETS = Registry("dataset")
METRICS = Registry("metric")

ALL = {r.kind: r for r in (SENSOR_LAYOUTS, FIELDS, ENCODERS, LOSSES, DISCRIMINATORS, DATASETS, METRICS)}
