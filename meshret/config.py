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

from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from .errors import ConfigError
from .registry import near_misses

RECIPES_DIR = Path(__file__).resolve().parent.parent / "recipes"


def recipe_path(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    q = RECIPES_DIR / f"{name}.yaml"
    if q.exists():
        return q
    known = list_recipes()
    raise ConfigError(f"recipe={name}: no such recipe{near_misses(name, known)} (recipes: {', '.join(known)})")


def list_recipes() -> list[str]:
    return sorted(p.stem for p in RECIPES_DIR.glob("*.yaml")) if RECIPES_DIR.exists() else []


def recipe_description(name: str) -> str:
    path = recipe_path(name)
    try:
        cfg = OmegaConf.load(path)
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


def _load_plain(path: Path, seen=()) -> dict:
    if path in seen:
        raise ConfigError(f"{path}: _base_ chain loops: {' -> '.join(map(str, seen))}")
    try:
        node = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    except Exception as exc:
        raise ConfigError(f"{path}: not a readable YAML recipe ({exc})") from exc
    base_name = node.pop("_base_", None)
    if base_name:
        candidate = (path.parent / f"{base_name}.yaml")
        base_path = candidate if candidate.exists() else recipe_path(str(base_name))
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
    plain.setdefault("name", path.stem)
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
