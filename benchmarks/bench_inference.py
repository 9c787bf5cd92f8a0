"""Inference speed of a recipe's network, the old windowed path beside the new one, and the encoder's GFLOP/s.

    python benchmarks/bench_inference.py [--recipe meshret pretrained] [--threads 1 2] [--repeats 3]
                                         [--seconds 20] [--strides FS:ST ...] [--serial] [--bundled] [--json out.json]

1. End to end from loaded characters: ``Retargeter(task).retarget(motion, source, target)`` on a
   ``--seconds`` clip (sensor extraction cached: one untimed call first), frames/s = clip frames at
   30 fps / seconds. ``old``: the windows one by one through ``task.retarget`` and the DMI encoder's plain
   arithmetic (``Retargeter.batched = False``, ``DMIEncoder.fast = False``: the code as it was);
   ``new``: batched windows, the clip's source features once, the fast encoder. Untrained weights (the
   residual head randomised so the output is not Copy; ``--bundled``: the ``pretrained`` recipe with the
   bundled weights, what users run, as the output stage's work depends on the pose). The clip
   is a real Mixamo dance (House Dancing, Mousey -> Warrok_W_Kurniawan, from ../shared/data) or, when
   that folder is absent, a procedural pair and a synthetic clip. A network with an output stage (the
   ``pretrained`` recipe's ``model.output_placement``) is timed with it (``new``, what users run) and
   without it (``bare``). ``--strides FS:ST ...`` adds rows of the new path with the network's per-frame
   latents on every FS-th frame (``Retargeter.feature_stride``) and the stage on every ST-th frame;
   ``--serial`` each of those rows again with :mod:`meshret.frame_threads` off (the frame ranges that
   otherwise run side by side on the threads run one after another).
2. ``--gflops`` (on by default): the paper-size DMI encoder (d_model 256, 6 layers, 288 sensors, L = 20,
   every pair valid) on ``--frames`` frames, FLOPs counted analytically (``DMIEncoder.flops_per_frame``:
   2 per multiply-add of its Linear layers), beside a plain (N × 256) @ (256 × 256) matmul, N = 16,384,
   measured in the same run with the same threads.

Medians over ``--repeats``, the rows of one thread count interleaved (repeat 1 of every row, then
repeat 2, ...: the machine's speed drifts over minutes); threads set with ``torch.set_num_threads``;
OMP_WAIT_POLICY is PASSIVE. The load average is printed: on a shared machine the absolute numbers move, the side-by-side
ratios much less.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SHARED = ROOT.parent / "shared" / "data" / "mixamo"


def load_pair(seconds: float):
    """(motion, source, target, description): the real clip when ../shared/data is there."""
    import meshret

    clip = SHARED / "motions" / "Mousey" / "House Dancing.bvh"
    if clip.exists():
        src = meshret.load_character(SHARED / "characters" / "Mousey.npz")
        tgt = meshret.load_character(SHARED / "characters" / "Warrok_W_Kurniawan.npz")
        m = meshret.load_motion(clip)
        m = m.slice(0, min(m.num_frames, int(round(seconds * m.fps))))
        return m, src, tgt, f"Mixamo House Dancing ({m.num_frames} frames at {m.fps:g} fps), Mousey -> Warrok"
    from meshret.procedural.bodies import make_character
    from meshret.motion import Motion
    from meshret.rotations import matrix_to_6d

    src, tgt = make_character("average", seed=0, name="a"), make_character("cartoon", seed=1, name="b")
    T = int(round(seconds * 30))
    g = torch.Generator().manual_seed(0)
    t = torch.linspace(0, seconds, T)[:, None, None]
    amp, freq, phase = torch.rand(3, 1, 22, 3, generator=g)
    aa = 0.6 * (amp - 0.5) * torch.sin(2 * torch.pi * (0.3 + freq) * t + 6 * phase)
    skew = torch.zeros(T, 22, 3, 3)
    skew[..., 0, 1], skew[..., 0, 2], skew[..., 1, 2] = -aa[..., 2], aa[..., 1], -aa[..., 0]
    R = torch.linalg.matrix_exp(skew - skew.transpose(-1, -2))
    root = torch.stack([10 * t[:, 0, 0], 90 + 3 * torch.sin(t[:, 0, 0]), 0 * t[:, 0, 0]], -1)
    motion = Motion(root, matrix_to_6d(R), 30.0, name="synthetic")
    return motion, src, tgt, f"procedural pair, synthetic clip ({T} frames)"


def make_task(recipe: str):
    from meshret.config import load_recipe, to_plain
    from meshret.task import MeshRetTask

    torch.manual_seed(0)
    task = MeshRetTask(to_plain(load_recipe(recipe, [])))
    head = getattr(task.net, "transformer", task.net)  # the paper's network's head, or the light network's
    if isinstance(getattr(head, "head", None), torch.nn.Linear):
        torch.nn.init.normal_(head.head.weight, std=0.01)
    return task


def set_path(retargeter, old: bool) -> None:
    retargeter.batched = not old
    dmi = getattr(retargeter.task.net, "dmi", None)
    if dmi is not None and hasattr(dmi, "fast"):
        dmi.fast = not old


def parse_strides(items) -> list[tuple[int, int | None]]:
    """``["1:3", "3:4"]`` -> [(1, 3), (3, 4)]: (the network's feature stride, the output stage's stride)."""
    out = []
    for item in items or []:
        fs, _, st = str(item).partition(":")
        out.append((int(fs), int(st) if st else None))
    return out


def bench_inference(recipe: str, threads: list[int], repeats: int, seconds: float, paths: list[str],
                    strides=(), serial: bool = False, bundled: bool = False) -> list[dict]:
    from meshret import frame_threads
    from meshret.retarget import Retargeter

    motion, src, tgt, what = load_pair(seconds)
    r = Retargeter.pretrained() if bundled and recipe == "pretrained" else Retargeter(make_task(recipe))
    if bundled and recipe == "pretrained":
        what += "; the bundled weights"
    frames30 = motion.resample(30.0).num_frames
    print(f"\n[{recipe}] {what}; {frames30} frames at 30 fps; windows of {r.window}, overlap {r.overlap}", flush=True)
    with torch.no_grad():
        r.retarget(motion.slice(0, 4), src, tgt)  # sensor extraction (cached from here on)
    rows, outs = [], {}
    own = getattr(r.task.net, "placement_options", None)
    stage = own() if callable(own) else None
    if stage:
        print(f"  with the network's output stage (arm placement {stage}); 'bare': the network without it", flush=True)
    # (row name, place_arms, feature stride): None = the network's own
    runs = [(p, None, None) for p in paths] + ([("bare", False, None)] if stage and "new" in paths else [])
    for fs, st in strides if "new" in paths else ():  # the new path again, side by side with the rows above
        place = {**stage, "stride": st} if stage and st else None
        runs.append((f"fs{fs}/st{st or (stage or {}).get('stride', 1)}", place, fs))
    if serial and "new" in paths:  # the rows again with the frame splits over threads off
        runs += [(f"{name} serial", place, fs) for name, place, fs in runs if name != "old"]
    def one_run(path, place, fs):
        set_path(r, path == "old")
        r.feature_stride = fs
        frame_threads.enabled = not path.endswith("serial")
        t0, c0 = time.perf_counter(), time.process_time()
        with torch.no_grad():
            out = r.retarget(motion, src, tgt, place_arms=place)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        r.feature_stride, frame_threads.enabled = None, True
        return out.rotations, wall, cpu

    for n in threads:
        torch.set_num_threads(n)
        times = {run[0]: [] for run in runs}
        cpu = {run[0]: [] for run in runs}
        for _ in range(repeats):  # the rows interleaved, so that they see the same machine (its speed drifts)
            for run in runs:
                outs[run[0]], wall, c = one_run(*run)
                times[run[0]].append(wall)
                cpu[run[0]].append(c)
        for path, _, _ in runs:
            med, med_cpu = statistics.median(times[path]), statistics.median(cpu[path])
            rows.append({"recipe": recipe, "threads": n, "path": path, "frames": frames30, "median_s": med,
                         "fps": frames30 / med, "cpu_s": med_cpu, "times_s": [round(x, 2) for x in times[path]],
                         "load": round(os.getloadavg()[0], 1)})
            print(f"  {n} thread(s) {path:>4}: median {med:7.2f} s = {frames30 / med:7.1f} frames/s; "
                  f"CPU {med_cpu:7.2f} s ({', '.join(f'{x:.2f}' for x in times[path])})", flush=True)
        if len(paths) == 2:
            old, new = (x for x in rows[-len(runs):][:2])
            print(f"  {n} thread(s): new / old speed = {new['fps'] / old['fps']:.2f}x wall, "
                  f"{old['cpu_s'] / new['cpu_s']:.2f}x CPU time", flush=True)
    if "old" in outs and "new" in outs:
        print(f"  max |old - new| of the output rotations (6D): {(outs['old'] - outs['new']).abs().max():.2e}")
    for name in (k for k in outs if k.startswith("fs") and "new" in outs):
        d = (outs[name] - outs["new"]).abs()
        print(f"  |{name} - new| of the output rotations (6D): mean {d.mean():.2e}, max {d.max():.2e}")
    set_path(r, False)
    frame_threads.enabled = True
    return rows


def consistent_field(T: int):
    """A paper-size field (288 sensors, L = 20, paper groups), every pair valid."""
    from tests.nets.test_dmi_fast import consistent_field as make

    field = make(1, T, L=20, p_valid=1.1)
    for g in field.values():
        g.validity.fill_(True)
    return field


def bench_gflops(threads: list[int], repeats: int, frames: int) -> list[dict]:
    from meshret.nets import DMIEncoder

    torch.manual_seed(0)
    enc = DMIEncoder(d_model=256, layers=6, chunk_points=262144).eval()
    field = consistent_field(frames)
    sizes = {g: tuple(f.values.shape[2:4]) for g, f in field.items()}
    height = torch.full((1,), 170.0)
    flops = {"old": enc.flops_per_frame(sizes, split=False), "new": enc.flops_per_frame(sizes, split=True)}
    print(f"\n[paper-size DMI encoder] {sum(K * M for K, M in sizes.values()):,} pairs per frame; FLOPs per frame: "
          f"old (plain) {flops['old'] / 1e9:.3f} G, new (first layer split) {flops['new'] / 1e9:.3f} G; "
          f"{frames} frames per call", flush=True)
    a, w = torch.randn(16384, 256), torch.randn(256, 256)

    def timed(fn):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        return time.perf_counter() - t0, time.process_time() - c0

    def encoder(path):
        enc.fast = path == "new"
        enc(field, height)

    rows = []
    for n in threads:
        torch.set_num_threads(n)
        t = {"mm": [], "old": [], "new": []}
        with torch.no_grad():
            torch.mm(a, w), encoder("old"), encoder("new")  # warm-up
            for _ in range(repeats):  # interleaved, so the three see the same load
                t["mm"].append(timed(lambda: [torch.mm(a, w) for _ in range(8)]))
                t["old"].append(timed(lambda: encoder("old")))
                t["new"].append(timed(lambda: encoder("new")))
        enc.fast = True
        med = {k: (statistics.median(x[0] for x in v), statistics.median(x[1] for x in v)) for k, v in t.items()}
        mm = 8 * 2 * a.shape[0] * 256 * 256 / med["mm"][0] / 1e9
        line = f"  {n} thread(s): matmul {mm:6.1f} GFLOP/s"
        for path in ("old", "new"):
            gf = flops[path] * frames / med[path][0] / 1e9
            rows.append({"threads": n, "path": path, "gflops": gf, "frames_per_s": frames / med[path][0],
                         "matmul_gflops": mm, "ratio": gf / mm, "cpu_s": med[path][1],
                         "load": round(os.getloadavg()[0], 1)})
            line += f"; encoder {path} {gf:6.1f} GFLOP/s = {gf / mm:4.0%} of it ({frames / med[path][0]:5.1f} frames/s)"
        print(line + f"; load {os.getloadavg()[0]:.1f}", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--recipe", nargs="+", default=["meshret", "pretrained"],
                    help="recipes to time (a missing one is reported and skipped)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0, help="clip length")
    ap.add_argument("--paths", nargs="+", default=["old", "new"], choices=["old", "new"])
    ap.add_argument("--frames", type=int, default=4, help="frames per encoder call of the GFLOP/s measurement")
    ap.add_argument("--no-gflops", action="store_true")
    ap.add_argument("--no-inference", action="store_true")
    ap.add_argument("--strides", nargs="*", default=[], metavar="FS[:ST]",
                    help="also time the new path with the network's latents on every FS-th frame "
                         "(Retargeter.feature_stride) and the output stage on every ST-th (its stride)")
    ap.add_argument("--serial", action="store_true",
                    help="also time each new-path row with meshret.frame_threads off (frame ranges one by one)")
    ap.add_argument("--bundled", action="store_true",
                    help="time the recipe pretrained with the bundled weights (what users run: the stage's work "
                         "depends on the pose) instead of untrained ones")
    ap.add_argument("--json", help="write the rows here")
    a = ap.parse_args(argv)
    from _common import existing_recipes, load_line

    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs, {load_line()}", flush=True)
    out = {"inference": [], "gflops": []}
    if not a.no_gflops:
        out["gflops"] = bench_gflops(a.threads, a.repeats, a.frames)
    if not a.no_inference:
        for recipe in existing_recipes(a.recipe):
            out["inference"] += bench_inference(recipe, a.threads, a.repeats, a.seconds, a.paths,
                                                parse_strides(a.strides), a.serial, a.bundled)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
