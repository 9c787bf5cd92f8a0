"""Map a rig's joint names onto the canonical 22-joint skeleton.

Naming schemes recognised (the ones in ``../shared/data``): Mixamo (``mixamorig:``/``mixamorigN:``
prefixes or bare), CMU "cgspeed" (``LowerBack``, ``Spine``, ``Spine1``, ``Neck1``, ``LHipJoint``),
Bandai Namco (``Chest``, ``UpperArm_L``, ``LowerArm_L``, ``UpperLeg_L`` …) and DAZ/Poser (``hip``,
``abdomen``, ``chest``, ``lShldr``, ``lForeArm``, ``lThigh``, ``lShin`` …). A user mapping file
(YAML or JSON, ``{canonical_name: rig_name}``) overrides the automatic choice.

Joints outside the canonical set fold into their nearest mapped ancestor (their skin weights add to
it, their rotations are absorbed). A rig that lacks ``Spine1`` or ``Spine2`` (Bandai, DAZ) gets a
*virtual* joint half way along the spine with an identity local rotation, which reproduces the rig's
poses exactly. Any other missing joint is an error that lists the missing joints and the names found.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from .errors import JointMappingError
from .skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS

#: Canonical joints that may be missing from a rig and are then synthesised half way along the chain.
VIRTUAL_OK = ("Spine1", "Spine2")

_SIDES = {"Left": ("left", "l"), "Right": ("right", "r")}


def normalize_name(name: str) -> str:
    """Lower-case name without namespace prefix (``mixamorig1:``), separators or a ``mixamorig_`` prefix."""
    name = name.rsplit(":", 1)[-1].rsplit("|", 1)[-1]
    name = re.sub(r"^mixamorig\d*_", "", name, flags=re.IGNORECASE)
    return re.sub(r"[^a-z0-9]", "", name.lower())


def _sided(table: dict[str, tuple[str, ...]]) -> dict[str, tuple[str, ...]]:
    """Expand ``{"{S}Arm": ("{s}arm",)}`` into left and right entries (``{s}``: left/l, ``{S}``: side)."""
    out: dict[str, tuple[str, ...]] = {}
    for key, aliases in table.items():
        if "{S}" not in key:
            out[key] = aliases
            continue
        for side, (long, short) in _SIDES.items():
            names = []
            for a in aliases:
                names.append(a.replace("{s}", long).replace("{l}", short))
            out[key.replace("{S}", side)] = tuple(names)
    return out


_LIMBS = {
    "{S}UpLeg": ("{s}upleg",),
    "{S}Leg": ("{s}leg",),
    "{S}Foot": ("{s}foot",),
    "{S}ToeBase": ("{s}toebase",),
    "{S}Shoulder": ("{s}shoulder",),
    "{S}Arm": ("{s}arm",),
    "{S}ForeArm": ("{s}forearm",),
    "{S}Hand": ("{s}hand",),
}

#: Alias tables per naming scheme: canonical joint -> normalised names, first found wins.
SCHEMES: dict[str, dict[str, tuple[str, ...]]] = {
    "mixamo": _sided({
        "Hips": ("hips",), "Spine": ("spine",), "Spine1": ("spine1",), "Spine2": ("spine2",),
        "Neck": ("neck",), "Head": ("head",), **_LIMBS,
    }),
    "cmu": _sided({
        "Hips": ("hips",), "Spine": ("lowerback",), "Spine1": ("spine",), "Spine2": ("spine1",),
        "Neck": ("neck",), "Head": ("head",), **_LIMBS,
    }),
    "bandai": _sided({
        "Hips": ("hips",), "Spine": ("spine",), "Spine2": ("chest",), "Neck": ("neck",), "Head": ("head",),
        "{S}UpLeg": ("upperleg{l}",), "{S}Leg": ("lowerleg{l}",), "{S}Foot": ("foot{l}",),
        "{S}ToeBase": ("toes{l}", "toe{l}"), "{S}Shoulder": ("shoulder{l}",), "{S}Arm": ("upperarm{l}",),
        "{S}ForeArm": ("lowerarm{l}",), "{S}Hand": ("hand{l}",),
    }),
    "daz": _sided({
        "Hips": ("hip", "hips"), "Spine": ("abdomen", "abdomenlower"), "Spine1": ("abdomen2", "abdomenupper"),
        "Spine2": ("chest", "chestlower"), "Neck": ("neck", "necklower"), "Head": ("head",),
        "{S}UpLeg": ("{l}thigh", "{l}thighbend"), "{S}Leg": ("{l}shin",), "{S}Foot": ("{l}foot",),
        "{S}ToeBase": ("{l}toe", "{l}toes", "{l}bigtoe"), "{S}Shoulder": ("{l}collar",),
        "{S}Arm": ("{l}shldr", "{l}shldrbend"), "{S}ForeArm": ("{l}forearm", "{l}forearmbend"),
        "{S}Hand": ("{l}hand",),
    }),
}


@dataclass
class JointMap:
    """How a rig's joints correspond to the canonical skeleton.

    Attributes:
        rig_names: the rig's joint names, ``J`` of them.
        source: for each of the 22 canonical joints, the rig joint index, or ``None`` when virtual.
        fold: for each rig joint, the canonical joint it belongs to (itself when mapped, otherwise its
            nearest mapped ancestor; joints above the hips fold into the hips).
        scheme: the naming scheme that matched (``mixamo``, ``cmu``, ``bandai``, ``daz``, ``user``).
    """

    rig_names: list[str]
    source: list[int | None]
    fold: list[int]
    scheme: str

    def describe(self) -> list[tuple[str, str]]:
        """(canonical, rig name or ``<virtual>``) for every canonical joint."""
        return [
            (c, self.rig_names[s] if s is not None else "<virtual>") for c, s in zip(CANONICAL_JOINTS, self.source)
        ]

    def to_dict(self) -> dict:
        return {"rig_names": self.rig_names, "source": self.source, "fold": self.fold, "scheme": self.scheme}

    @classmethod
    def from_dict(cls, d: dict) -> "JointMap":
        return cls(list(d["rig_names"]), list(d["source"]), list(d["fold"]), d["scheme"])


def load_mapping_file(path) -> dict[str, str]:
    """Read a user mapping ``{canonical: rig_name}`` from YAML or JSON."""
    path = Path(path)
    text = path.read_text()
    if path.suffix.lower() == ".json":
        data = json.loads(text)
    else:
        from omegaconf import OmegaConf

        data = OmegaConf.to_container(OmegaConf.create(text))
    if not isinstance(data, dict):
        raise JointMappingError(f"{path}: a joint mapping file must hold {{canonical_name: rig_name}}")
    unknown = [k for k in data if k not in CANONICAL_JOINTS]
    if unknown:
        raise JointMappingError(f"{path}: unknown canonical joints {unknown}; canonical are {list(CANONICAL_JOINTS)}")
    return {str(k): str(v) for k, v in data.items()}


def _is_ancestor(parents, a: int, b: int) -> bool:
    """True when rig joint ``a`` is a strict ancestor of ``b``."""
    p = parents[b]
    while p >= 0:
        if p == a:
            return True
        p = parents[p]
    return False


def _try_scheme(names, parents, table) -> list[int | None]:
    norm = [normalize_name(n) for n in names]
    first: dict[str, int] = {}
    for i, n in enumerate(norm):
        first.setdefault(n, i)
    return [next((first[a] for a in table.get(c, ()) if a in first), None) for c in CANONICAL_JOINTS]


def _missing(source) -> list[str]:
    return [c for c, s in zip(CANONICAL_JOINTS, source) if s is None and c not in VIRTUAL_OK]


def map_joints(names, parents, mapping: dict[str, str] | str | Path | None = None, *, where: str = "rig") -> JointMap:
    """Map rig joints onto the canonical skeleton.

    Args:
        names: the rig's joint names (J).
        parents: the rig's parent indices (J), -1 for roots.
        mapping: optional user mapping ``{canonical: rig_name}`` or a path to a YAML/JSON file holding one.
        where: the file the rig came from, for error messages.

    Raises:
        JointMappingError: naming the missing canonical joints and the names found.
    """
    names = list(names)
    parents = [int(p) for p in parents]
    if isinstance(mapping, (str, Path)):
        mapping = load_mapping_file(mapping)
    if mapping:
        index = {n: i for i, n in enumerate(names)}
        bad = {c: r for c, r in mapping.items() if r not in index}
        if bad:
            raise JointMappingError(f"{where}: mapping names joints the rig lacks: {bad}; rig joints: {names}")
        source = [index.get(mapping[c]) if c in mapping else None for c in CANONICAL_JOINTS]
        auto = _best_scheme(names, parents)[1]
        source = [s if s is not None else a for s, a in zip(source, auto)]
        scheme = "user"
    else:
        scheme, source = _best_scheme(names, parents)
    missing = _missing(source)
    if missing:
        raise JointMappingError(
            f"{where}: cannot map the skeleton onto the canonical 22 joints; missing {missing}. "
            f"Joints found: {names}. Pass a mapping file ({{canonical: rig_name}}) to map them by hand."
        )
    _check_hierarchy(names, parents, source, where)
    return JointMap(names, source, _fold(parents, source), scheme)


def _best_scheme(names, parents) -> tuple[str, list[int | None]]:
    best = None
    for scheme, table in SCHEMES.items():
        source = _try_scheme(names, parents, table)
        score = (-len(_missing(source)), sum(s is not None for s in source))
        if best is None or score > best[0]:
            best = (score, scheme, source)
    return best[1], best[2]


def _check_hierarchy(names, parents, source, where) -> None:
    for c, s in enumerate(source):
        p = CANONICAL_PARENTS[c]
        while p >= 0 and source[p] is None:
            p = CANONICAL_PARENTS[p]
        if s is None or p < 0:
            continue
        if not _is_ancestor(parents, source[p], s):
            raise JointMappingError(
                f"{where}: joint {names[s]!r} (mapped to {CANONICAL_JOINTS[c]}) is not below "
                f"{names[source[p]]!r} (mapped to {CANONICAL_JOINTS[p]}); the hierarchy does not match"
            )


def _fold(parents, source) -> list[int]:
    canon_of = {s: c for c, s in enumerate(source) if s is not None}
    fold = []
    for j in range(len(parents)):
        k = j
        while k >= 0 and k not in canon_of:
            k = parents[k]
        fold.append(canon_of[k] if k >= 0 else 0)
    return fold
