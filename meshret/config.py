"""Recipes: YAML files read by omegaconf, inheriting from a base, with command-line overrides.

A recipe may name a base with ``_base_: NAME`` (a recipe name or a path relative to it). The child is
merged over the base, except that a node whose ``type`` changes is *replaced*, not merged (a
``distance_matrix`` field does not inherit the ``dmi`` field's keys). Command-line overrides
``key=value`` (omegaconf dot-list syntax) are then merged under struct checking: a key that does not
exist fails with :class:`~meshret.errors.ConfigError` naming the key path and its near misses. A new
key can be added on purpose with a leading ``+`` (``+trainer.limit_val_batches=2``). A node's type
can be swapped from the command line (``field.type=distance_matrix``): its other keys are then
dropped unless given too.
"""

from __future__ import annotations

from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from .errors import ConfigError
from .registry import near_misses


def shipped(folder: str) -> Traversable:
    """A folder of YAML files shipped inside the package (``recipes``, ``sweeps``), read through
    :mod:`importlib.resources` so an installed wheel finds them as an editable checkout does."""
    return resources.files(__package__) / folder


def shipped_names(folder: str) -> list[str]:
    """The stems of the ``*.yaml``/``*.yml`` files of a shipped folder, sorted."""
    d = shipped(folder)
    if not d.is_dir():
        return []
    return sorted(Path(f.name).stem for f in d.iterdir() if f.name.endswith((".yaml", ".yml")))


def shipped_file(folder: str, name: str) -> Traversable | None:
    """The shipped ``<folder>/<name>.yaml`` (or ``.yml``), or None."""
    for ext in (".yaml", ".yml"):
        f = shipped(folder) / f"{name}{ext}"
        if f.is_file():
            return f
    return None


def recipe_path(name: str) -> Path | Traversable:
    """A recipe file: a path to a YAML file, or the name of a shipped recipe (``quickstart``)."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    q = shipped_file("recipes", name)
    if q is not None:
        return q
    known = list_recipes()
    raise ConfigError(f"recipe={name}: no such recipe{near_misses(name, known)} (recipes: {', '.join(known)})")


def list_recipes() -> list[str]:
    return shipped_names("recipes")


#: ``meshret fit`` arguments that are not recipe keys (``recipe=NAME`` and the run's own settings).
META_KEYS = ("recipe", "ckpt_path", "run_name")


def split_args(items) -> tuple[str, dict, list[str]]:
    """``recipe=NAME key=value ...`` -> (recipe name, {meta key: value}, [recipe overrides]).

    The recipe defaults to ``quickstart``; :data:`META_KEYS` other than ``recipe`` go to the dict.
    """
    recipe, meta, overrides = "quickstart", {}, []
    for item in items:
        key = item.split("=", 1)[0]
        if key == "recipe":
            recipe = item.split("=", 1)[1]
        elif key in META_KEYS:
            meta[key] = item.split("=", 1)[1]
        else:
            overrides.append(item)
    return recipe, meta, overrides


def _load_yaml(path):
    with path.open("r") as f:
        return OmegaConf.load(f)


def recipe_description(name: str) -> str:
    path = recipe_path(name)
    try:
        cfg = _load_yaml(path)
    except Exception as exc:
        raise ConfigError(f"{path}: not a readable YAML recipe ({exc})") from exc
    return str(cfg.get("description", "")).strip().splitlines()[0] if cfg.get("description") else ""


def _merge_replacing(base, child):
    """Merge ``child`` over ``base``; a dict node whose ``type`` differs replaces the base node."""
    if isinstance(base, dict) and isinstance(child, dict):
        if "type" in child and "type" in base and child["type"] != base["type"]:
            return dict(child)
        out = dict(base)
        for k, v in child.items():
            out[k] = _merge_replacing(base[k], v) if k in base else v
        return out
    return child


def _load_plain(path, seen=()) -> dict:
    if str(path) in map(str, seen):
        raise ConfigError(f"{path}: _base_ chain loops: {' -> '.join(map(str, seen))}")
    try:
        node = OmegaConf.to_container(_load_yaml(path), resolve=False)
    except Exception as exc:
        raise ConfigError(f"{path}: not a readable YAML recipe ({exc})") from exc
    base_name = node.pop("_base_", None)
    if base_name:
        parent = getattr(path, "parent", None)
        candidate = parent / f"{base_name}.yaml" if parent is not None else None
        base_path = candidate if candidate is not None and candidate.is_file() else recipe_path(str(base_name))
        node = _merge_replacing(_load_plain(base_path, seen + (path,)), node)
    return node


def _key_exists(cfg: DictConfig, dotted: str) -> tuple[bool, str, list[str]]:
    node = cfg
    parts = dotted.split(".")
    for i, part in enumerate(parts):
        if isinstance(node, DictConfig):
            if part not in node.keys():  # `in node` is False for a mandatory `???` value
                return False, ".".join(parts[: i + 1]), [str(k) for k in node.keys()]
            if OmegaConf.is_missing(node, part):
                return (True, dotted, []) if i == len(parts) - 1 else (False, ".".join(parts[: i + 1]), [])
            node = node[part]
        elif isinstance(node, ListConfig):
            if not part.isdigit() or int(part) >= len(node):
                return False, ".".join(parts[: i + 1]), [str(j) for j in range(len(node))]
            node = node[int(part)]
        else:
            return False, ".".join(parts[: i + 1]), []
    return True, dotted, []


def load_recipe(name: str, overrides=()) -> DictConfig:
    """The resolved recipe ``name`` with ``key=value`` overrides applied (struct-checked)."""
    path = recipe_path(name)
    plain = _load_plain(path)
    plain.setdefault("name", Path(path.name).stem)
    cfg = OmegaConf.create(plain)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected key=value")
        key, value = item.split("=", 1)
        add = key.startswith("+")
        key = key.lstrip("+")
        if key in ("recipe",):
            continue
        ok, where, options = _key_exists(cfg, key)
        if not ok and not add:
            leaf = where.rsplit(".", 1)[-1]
            raise ConfigError(f"{where}: unknown recipe key{near_misses(leaf, options)}"
                              f" (keys here: {', '.join(options) if options else 'none'}; use +{key}=... to add one)")
        parsed = OmegaConf.from_dotlist([f"{key}={value}"])
        leaf_key = key.rsplit(".", 1)
        if leaf_key[-1] == "type" and ok:
            parent = OmegaConf.select(cfg, leaf_key[0]) if len(leaf_key) > 1 else cfg
            new_type = OmegaConf.select(parsed, key)
            if isinstance(parent, DictConfig) and parent.get("type") != new_type:
                # a type swap replaces the node (its old keys belong to the old type)
                OmegaConf.update(cfg, leaf_key[0], {"type": new_type}, merge=False)
                continue
        OmegaConf.update(cfg, key, OmegaConf.select(parsed, key), merge=True, force_add=add)
    return cfg


def to_plain(cfg) -> dict:
    """A resolved recipe as plain containers (for checkpoints: never a DictConfig)."""
    return OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, (DictConfig, ListConfig)) else cfg


def diff_keys(a, b, prefix: str = "") -> set[str]:
    """Dotted keys whose values differ between two plain recipes (for the ablation tests)."""
    out: set[str] = set()
    if isinstance(a, dict) and isinstance(b, dict):
        for k in set(a) | set(b):
            key = f"{prefix}{k}"
            if k not in a or k not in b:
                out.add(key)
            else:
                out |= diff_keys(a[k], b[k], key + ".")
        return out
    if a != b:
        out.add(prefix.rstrip("."))
    return out
