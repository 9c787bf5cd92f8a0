"""Map a rig's joint names onto the canonical 22-joint skeleton.

Naming schemes recognised (the ones in ``../shared/data``): Mixamo (``mixamorig:``/``mixamorigN:``
prefixes or bare), CMU "cgspeed" (``LowerBack``, ``Spine``, ``Spine1``, ``Neck1``, ``LHipJoint``),
Bandai Namco (``Chest``, ``UpperArm_L``, ``LowerArm_L``, ``UpperLeg_L`` …) and DAZ/Poser (``hip``,
``abdomen``, ``chest``, ``lShldr``, ``lForeArm``, ``lThigh``, ``lShin`` …). A user mapping file
(YAML or JSON, ``{canonical_name: rig_name}``) overrides the automatic choice.

Joints outside the canonical set (twist bones, a ``Pelvis``, ``Neck1``, fingers) fold into their nearest
mapped ancestor (their skin weights add to it, their rotations are absorbed).

A canonical joint the rig lacks is *synthesised*: it gets an identity local rotation (so it reproduces
the rig's poses exactly: its children move as they did) and a fixed rest position, by one rule per
joint (:data:`SYNTHESIS_RULES`):

* middle joints (``Spine``, ``Spine1``, ``Spine2``, ``Neck``, ``LeftShoulder``, ``RightShoulder``): the
  missing joints of a chain are spread evenly on the segment between the nearest joint above them and
  the nearest joint below them on the chain (Hips → Spine → Spine1 → Spine2 → Neck → Head;
  Spine2 → Shoulder → Arm). A rig with ``hip, abdomen, chest, neck, head`` gets ``Spine1`` half way
  between ``abdomen`` and ``chest``;
* leaves (``LeftToeBase``, ``RightToeBase``): the foot's position plus :data:`TOE_FRACTION` × the shin
  length along the rig's forward axis and as much downwards (45° down the foot's forward axis; the ten
  shared Mixamo characters measure 0.38–0.95 × shin, 33–60° down). The forward axis is ``left × up``
  from the rig's hips and shoulders (+Z for Mixamo).

Mapping reports the synthesised joints in *one* :class:`JointMapWarning` line. Only a rig without the
joints that carry the motion (:data:`REQUIRED`: hips, head, both upper arms, forearms, hands, thighs,
shins and feet) is refused, with the list of what is missing and how to pass a mapping file.
"""

from __future__ import annotations

import json
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import JointMappingError
from .skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS

#: Canonical joints a rig must have: the ones that carry the motion. Every other one can be synthesised.
REQUIRED = ("Hips", "Head", *(f"{s}{j}" for s in ("Left", "Right")
                              for j in ("Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot")))

#: The rule that places each synthesisable joint (identity local rotation for all of them).
SYNTHESIS_RULES: dict[str, str] = {
    **{j: "spread evenly along the spine chain Hips-Spine-Spine1-Spine2-Neck-Head"
       for j in ("Spine", "Spine1", "Spine2", "Neck")},
    **{f"{s}Shoulder": f"spread evenly between Spine2 and {s}Arm" for s in ("Left", "Right")},
    **{f"{s}ToeBase": f"{s}Foot + 0.4 x shin length forward and down (45 deg)" for s in ("Left", "Right")},
}

#: Distance of a synthesised toe from the foot, forward and down each, as a fraction of the shin length.
TOE_FRACTION = 0.4

#: Canonical joints whose chain continues in the next canonical index (spine and shoulder chains).
_CHAIN_NEXT = {0: 1, 1: 2, 2: 3, 3: 4, 4: 5, 14: 15, 18: 19}

_SIDES = {"Left": ("left", "l"), "Right": ("right", "r")}


class JointMapWarning(UserWarning):
    """A rig mapped with synthesised joints (one warning per rig, listing them)."""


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
        """(canonical, rig name or ``<synthesised: rule>``) for every canonical joint."""
        return [
            (c, self.rig_names[s] if s is not None else f"<synthesised: {SYNTHESIS_RULES.get(c, 'identity')}>")
            for c, s in zip(CANONICAL_JOINTS, self.source)
        ]

    @property
    def synthesised(self) -> list[str]:
        """Canonical joints the rig lacks (identity local rotation, rest position by :data:`SYNTHESIS_RULES`)."""
        return [c for c, s in zip(CANONICAL_JOINTS, self.source) if s is None]

    @property
    def folded(self) -> dict[str, str]:
        """Rig joints outside the canonical set -> the canonical joint they fold into."""
        mapped = {s for s in self.source if s is not None}
        return {n: CANONICAL_JOINTS[f] for j, (n, f) in enumerate(zip(self.rig_names, self.fold)) if j not in mapped}

    def to_dict(self) -> dict:
        return {"rig_names": self.rig_names, "source": self.source, "fold": self.fold, "scheme": self.scheme}

    @classmethod
    def from_dict(cls, d: dict) -> "JointMap":
        return cls(list(d["rig_names"]), list(d["source"]), list(d["fold"]), d["scheme"])


def load_mapping_file(path) -> dict[str, str]:
    """Read a user mapping from YAML or JSON: ``{their_name: canonical_name}`` (``{canonical: theirs}`` also read).

    Returns:
        ``{canonical_name: rig_name}``. Each entry is read in the direction that names a canonical joint.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise JointMappingError(f"{path}: cannot read the joint mapping file ({exc.strerror or exc})") from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            from omegaconf import OmegaConf

            data = OmegaConf.to_container(OmegaConf.create(text))
    except Exception as exc:  # noqa: BLE001 - any parser error is the file's fault
        raise JointMappingError(f"{path}: not a JSON/YAML joint mapping ({type(exc).__name__}: "
                                f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if not isinstance(data, dict):
        raise JointMappingError(f"{path}: a joint mapping file must hold {{their_name: canonical_name}}")
    return normalize_mapping(data, where=str(path))


def normalize_mapping(data: dict, where: str = "mapping") -> dict[str, str]:
    """``{their_name: canonical}`` or ``{canonical: their_name}`` entries as ``{canonical: their_name}``."""
    out: dict[str, str] = {}
    for k, v in data.items():
        k, v = str(k), str(v)
        if v in CANONICAL_JOINTS:
            out[v] = k
        elif k in CANONICAL_JOINTS:
            out[k] = v
        else:
            raise JointMappingError(f"{where}: entry {k!r}: {v!r} names no canonical joint; expected "
                                    f"{{their_name: canonical_name}} with canonical names {list(CANONICAL_JOINTS)}")
    return out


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
    return [c for c, s in zip(CANONICAL_JOINTS, source) if s is None and c in REQUIRED]


def map_joints(names, parents, mapping: dict[str, str] | str | Path | None = None, *, where: str = "rig",
               warn: bool = True) -> JointMap:
    """Map rig joints onto the canonical skeleton.

    Args:
        names: the rig's joint names (J).
        parents: the rig's parent indices (J), -1 for roots.
        mapping: optional user mapping ``{their_name: canonical}`` (or ``{canonical: their_name}``) or a path
            to a YAML/JSON file holding one; joints it does not name are mapped automatically.
        where: the file the rig came from, for messages.
        warn: issue one :class:`JointMapWarning` listing the synthesised joints, if any.

    Raises:
        JointMappingError: naming the missing :data:`REQUIRED` joints, the names found and the mapping option.
    """
    names = list(names)
    parents = [int(p) for p in parents]
    if isinstance(mapping, (str, Path)):
        mapping = load_mapping_file(mapping)
    if isinstance(mapping, dict):
        mapping = normalize_mapping(mapping)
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
            f"{where}: cannot map the skeleton: no joint for {missing} (these carry the motion; toes, neck, "
            f"spine and shoulder joints would be synthesised). Joints found: {names}. Name them in a mapping "
            f"file ({{their_name: canonical_name}}, JSON or YAML) and pass it with --joint-map FILE."
        )
    _check_hierarchy(names, parents, source, where)
    jmap = JointMap(names, source, _fold(parents, source), scheme)
    if warn and jmap.synthesised:
        warnings.warn(JointMapWarning(
            f"{where}: the rig lacks {', '.join(jmap.synthesised)}; synthesised with identity rotation "
            f"(middle joints spread along their chain, toes ahead of the feet)"), stacklevel=2)
    return jmap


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


def _forward(pos: np.ndarray) -> np.ndarray:
    """Horizontal facing direction ``left × up`` of (22, 3) canonical rest positions; +Z when degenerate."""
    left = pos[15] + pos[6] - pos[19] - pos[10]  # LeftArm + LeftUpLeg - RightArm - RightUpLeg
    f = np.cross(left, [0.0, 1.0, 0.0])
    f[1] = 0.0
    n = np.linalg.norm(f)
    return f / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])


def synthesise_rest_positions(pos, source) -> np.ndarray:
    """Rest positions of the synthesised joints, by :data:`SYNTHESIS_RULES`.

    Args:
        pos: (22, 3) canonical rest positions (cm, Y up); rows of mapped joints are used, others ignored.
        source: :attr:`JointMap.source` (None for a synthesised joint).

    Returns:
        (22, 3) float64 copy of ``pos`` with every synthesised row filled.
    """
    pos = np.array(pos, dtype=np.float64)
    known = [s is not None for s in source]
    for c in range(len(source)):  # parents come first, so the joint above a run is always known
        if known[c]:
            continue
        if c in (9, 13):  # toes: leaves ahead of the foot
            foot, shin = pos[c - 1], np.linalg.norm(pos[c - 1] - pos[c - 2])
            pos[c] = foot + TOE_FRACTION * shin * (_forward(pos) - np.array([0.0, 1.0, 0.0]))
            known[c] = True
            continue
        run, d = [c], _CHAIN_NEXT[c]
        while not known[d]:
            run.append(d)
            d = _CHAIN_NEXT[d]
        a = CANONICAL_PARENTS[c]
        for k, j in enumerate(run, start=1):
            t = k / (len(run) + 1)
            pos[j] = (1 - t) * pos[a] + t * pos[d]
            known[j] = True
    return pos
