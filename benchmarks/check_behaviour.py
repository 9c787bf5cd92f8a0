"""Compare two retargeting outputs and print the largest rotation and translation difference.

    python benchmarks/check_behaviour.py A.bvh B.bvh [--tol 1e-5]
    python benchmarks/check_behaviour.py A.npz B.npz

For "behaviour unchanged" checks: the same clip retargeted by two versions of the code (for example a
worktree of an older commit and this one, with the same checkpoint). Inputs:

* ``.bvh``: the files' own channels, read in float64 (:func:`meshret.io.bvh.parse_bvh` and
  :func:`~meshret.io.bvh.bvh_local_transforms`); joints matched by name;
* ``.npz``: arrays ``rotations`` (T, J, 6) continuous-6D or (T, J, 3, 3), and optionally ``root``
  (T, 3) cm; joints matched by index.

The rotation difference of a joint in a frame is the geodesic angle between the two local rotations,
``2 asin(|R_a - R_b|_F / sqrt 8)`` in radians (exact for rotation matrices, and well conditioned near
zero where ``acos((tr - 1) / 2)`` is not). Translations (BVH position channels or ``root``): the largest
distance, cm. When the frame counts differ, the common first frames are compared and the counts said.
Exit code 1 when the rotation difference reaches ``--tol``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _from_6d(x: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3), the columns Gram-Schmidt-orthonormalised (as meshret.rotations)."""
    import torch

    from meshret.rotations import rotation_6d_to_matrix

    return rotation_6d_to_matrix(torch.from_numpy(x.astype(np.float64))).numpy()


def load(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(joint names, (T, J, 3, 3) local rotations, (T, J, 3) local translations) in float64."""
    if path.suffix.lower() == ".bvh":
        from meshret.io.bvh import bvh_local_transforms, parse_bvh

        data = parse_bvh(path)
        local = bvh_local_transforms(data)
        return list(data.names), local[..., :3, :3], local[..., :3, 3]
    if path.suffix.lower() == ".npz":
        with np.load(path) as z:
            rot = np.asarray(z["rotations"], dtype=np.float64)
            rot = _from_6d(rot) if rot.shape[-1] == 6 else rot
            root = np.asarray(z["root"], dtype=np.float64) if "root" in z else np.zeros((rot.shape[0], 3))
        trans = np.zeros(rot.shape[:2] + (3,))
        trans[:, 0] = root
        return [str(j) for j in range(rot.shape[1])], rot, trans
    raise SystemExit(f"{path}: expected a .bvh or .npz file")


def rotation_difference(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """(..., 3, 3) twice -> (...) geodesic angle between them, radians."""
    d = np.linalg.norm(Ra - Rb, axis=(-2, -1)) / np.sqrt(8.0)
    return 2.0 * np.arcsin(np.clip(d, 0.0, 1.0))


def compare(a: Path, b: Path) -> dict:
    names_a, Ra, ta = load(a)
    names_b, Rb, tb = load(b)
    common = [n for n in names_a if n in names_b]
    if not common:
        raise SystemExit(f"{a} and {b} share no joint names")
    ia, ib = [names_a.index(n) for n in common], [names_b.index(n) for n in common]
    T = min(Ra.shape[0], Rb.shape[0])
    ang = rotation_difference(Ra[:T, ia], Rb[:T, ib])  # (T, J)
    dist = np.linalg.norm(ta[:T, ia] - tb[:T, ib], axis=-1)
    f, j = np.unravel_index(int(ang.argmax()), ang.shape) if ang.size else (0, 0)
    return {"frames": (Ra.shape[0], Rb.shape[0]), "compared": T, "joints": len(common),
            "only_a": sorted(set(names_a) - set(names_b)), "only_b": sorted(set(names_b) - set(names_a)),
            "max_rad": float(ang.max()) if ang.size else 0.0, "mean_rad": float(ang.mean()) if ang.size else 0.0,
            "worst": (int(f), common[j]), "max_cm": float(dist.max()) if dist.size else 0.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--tol", type=float, default=1e-5, help="rotation difference (radians) that fails")
    args = ap.parse_args(argv)
    r = compare(args.a, args.b)
    fa, fb = r["frames"]
    print(f"frames {fa} vs {fb}" + (f" (the first {r['compared']} compared)" if fa != fb else "")
          + f"; {r['joints']} joints by name"
          + (f"; only in A: {', '.join(r['only_a'])}" if r["only_a"] else "")
          + (f"; only in B: {', '.join(r['only_b'])}" if r["only_b"] else ""))
    print(f"max rotation difference {r['max_rad']:.3e} rad ({np.degrees(r['max_rad']):.3e} deg) at frame "
          f"{r['worst'][0]}, joint {r['worst'][1]}; mean {r['mean_rad']:.3e} rad")
    print(f"max translation difference {r['max_cm']:.3e} cm")
    ok = r["max_rad"] < args.tol
    print(f"{'same' if ok else 'DIFFERENT'} within {args.tol:g} rad")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
