"""``meshret components [--kind KIND] [--plugin MODULE ...]``: every registered component and its origin.

Lists each registry of :data:`meshret.registry.ALL` (sensor layouts, fields, encoders, losses,
discriminators, datasets, metrics): the component's name and where it came from (``built-in``, the
distribution of an entry-point plugin, or ``plugins: <module>`` for a recipe module given with
``--plugin``), then the plugins loaded and those that failed to load (with their error).
"""

from __future__ import annotations

from ..errors import ConfigError


def add_arguments(p) -> None:
    p.add_argument("--kind", action="append", metavar="KIND",
                   help="only this kind (e.g. 'sensor layout', sensor_layout, loss, losses); repeatable")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="also import this module as a recipe plugin (plugins: [MODULE]); repeatable")


def _norm(kind: str) -> str:
    return " ".join(str(kind).lower().replace("_", " ").replace("-", " ").split())


def resolve_kind(kind: str) -> str:
    """A registry kind from a loose spelling: ``sensor_layout``, ``layouts``, ``losses``, ``Loss``..."""
    from ..registry import ALL, near_misses

    k = _norm(kind)
    for name in ALL:
        if k in (name, name + "s", name + "es") or k in (name.split()[-1], name.split()[-1] + "s"):
            return name
    raise ConfigError(f"--kind {kind!r}: unknown component kind{near_misses(k, ALL)} (kinds: {', '.join(ALL)})")


def rows(kinds=None) -> list[tuple[str, str, str]]:
    """(kind, name, origin) of every registered component (after loading the plugins)."""
    from ..registry import ALL

    out = []
    for kind, reg in ALL.items():
        if kinds and kind not in kinds:
            continue
        for name in reg.names():
            out.append((kind, name, reg.origin(name)))
    return out


def run(args) -> int:
    from .. import plugins

    plugins.load_all()
    if args.plugin:
        plugins.import_module_plugins(args.plugin)
    kinds = [resolve_kind(k) for k in args.kind] if args.kind else None
    table = rows(kinds)
    header = ("KIND", "NAME", "ORIGIN")
    w = [max([len(header[i])] + [len(r[i]) for r in table]) for i in range(3)]
    print(f"{header[0]:<{w[0]}}  {header[1]:<{w[1]}}  {header[2]}")
    for kind, name, origin in table:
        print(f"{kind:<{w[0]}}  {name:<{w[1]}}  {origin}")
    if plugins.disabled():
        print(f"\nplugins: autoloading is off ({plugins.DISABLE_ENV} is set)")
    print("\nplugins loaded:" + ("" if plugins.LOADED else " none"))
    for p in plugins.LOADED:
        comps = ", ".join(f"{k} {n}" for k, n in p.components) or "nothing registered"
        print(f"  {p.describe()} -> {comps}")
    print("plugins failed:" + ("" if plugins.FAILED else " none"))
    for p in plugins.FAILED:
        print(f"  {p.describe()}: {p.error}")
    return 0
