"""Cold start benchmark: whole processes timed from outside with ``farm-bench`` (start-up included).

    python benchmarks/bench_cold_start.py [--runs 5] [--timeout 600]

Rows (the median of ``--runs`` runs after one warm-up; cold = a fresh, empty ``MESHRET_CACHE`` for every
run, warm = a cache the warm-up filled):

1. ``meshret --help`` (the CLI's import time: no torch);
2. ``python -c "import torch"``: the floor every command that computes pays;
3. ``import meshret`` plus loading a character and extracting its sensors, cold and warm;
4. ``meshret retarget --ckpt none --refine 0`` of a 5-s clip onto a new target, end to end, cold and warm;
5. ``meshret retarget`` of the same clip with the bundled network (no ``--ckpt``), cold and warm.

Threads: ``--threads`` (default 2) sets ``OMP_NUM_THREADS``. Quote the median wall *and* cpu (user +
sys) rows: on a shared machine the wall time includes waiting for a core, the cpu time does not.

Rows 2 and 3 need ``../shared/data/mixamo`` (Mousey's Angry clip cut to 5 s, Warrok as the new target);
they are skipped with a message when it is absent. ``farm-bench`` must be on the PATH.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("MESHRET_SHARED_DATA", ROOT.parent / "shared" / "data")) / "mixamo"
PY = sys.executable


def _clip_5s(src: Path, out: Path) -> Path:
    """The first 5 s of a BVH (header kept, frame count rewritten)."""
    lines = src.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION")
    frame_time = float(lines[k + 2].split(":")[1])
    n = int(round(5.0 / frame_time))
    out.write_text("\n".join(lines[:k + 1] + [f"Frames: {n}", lines[k + 2]] + lines[k + 3:k + 3 + n]) + "\n")
    return out


def bench(label: str, cmd: str, runs: int, timeout: int) -> None:
    """One farm-bench call; prints its report under ``label``."""
    print(f"\n## {label}\n$ {cmd}", flush=True)
    proc = subprocess.run(["farm-bench", "-n", str(runs), "--warmup", "1", "--timeout", str(timeout), "--",
                           "sh", "-c", cmd], capture_output=True, text=True, cwd=ROOT)
    print(proc.stdout.strip() or proc.stderr.strip(), flush=True)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--timeout", type=int, default=600)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--only", default="", help="comma-separated row numbers to run (default: all)")
    args = ap.parse_args()
    rows = {int(r) for r in args.only.split(",") if r.strip()} or {1, 2, 3, 4, 5}
    if shutil.which("farm-bench") is None:
        print("skipped: farm-bench is not on the PATH")
        return 0
    env = f"PYTHONPATH={ROOT} OMP_NUM_THREADS={args.threads}"
    if 1 in rows:
        bench("meshret --help", f"{env} exec {PY} -m meshret --help >/dev/null", args.runs, args.timeout)
    if 2 in rows:
        bench("import torch (the floor)", f"{env} exec {PY} -c 'import torch'", args.runs, args.timeout)
    if not SHARED.exists():
        print(f"skipped the character rows: no {SHARED}")
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="meshret-bench-"))
    try:
        clip = _clip_5s(SHARED / "motions" / "Mousey" / "Angry.bvh", tmp / "Angry_5s.bvh")
        src, tgt = SHARED / "characters" / "Mousey.npz", SHARED / "characters" / "Warrok_W_Kurniawan.npz"
        warm_cache = tmp / "warm-cache"
        sensors = (f"import meshret; from meshret.sensors import extract_sensors; "
                   f"extract_sensors(meshret.load_character('{tgt}'))")
        cold = f'MESHRET_CACHE=$(mktemp -d {tmp}/cold-XXXX) {env}'
        if 3 in rows:
            bench("sensors of a new character, cold (empty cache)", f"{cold} exec {PY} -c \"{sensors}\"", args.runs,
                  args.timeout)
            bench("sensors of a character, warm (cached)",
                  f"MESHRET_CACHE={warm_cache} {env} exec {PY} -c \"{sensors}\"", args.runs, args.timeout)
        retarget = (f"-m meshret retarget --ckpt none --refine 0 --motion '{clip}' --source {src} --target {tgt} "
                    f"--out {tmp}/out.bvh {tmp}/out.glb >/dev/null")
        if 4 in rows:
            bench("retarget 5 s onto a new target with Copy, cold (empty cache)", f"{cold} exec {PY} {retarget}",
                  args.runs, args.timeout)
            bench("retarget 5 s with Copy, warm (cached sensors)",
                  f"MESHRET_CACHE={warm_cache} {env} exec {PY} {retarget}", args.runs, args.timeout)
        network = (f"-m meshret retarget --motion '{clip}' --source {src} --target {tgt} --out {tmp}/net.bvh "
                   f">/dev/null")
        if 5 in rows:
            bench("retarget 5 s onto a new target with the bundled network, cold (empty cache)",
                  f"{cold} exec {PY} {network}", args.runs, args.timeout)
            bench("retarget 5 s with the bundled network, warm (cached sensors)",
                  f"MESHRET_CACHE={warm_cache} {env} exec {PY} {network}", args.runs, args.timeout)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
