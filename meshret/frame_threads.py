"""Frame-local work split over threads: each thread a contiguous range of frames, its ops single-threaded.

Inference runs many small tensor ops per frame block (sensor skinning, pair selection, grid reads of
a few thousand points): split inside each op over two intra-op threads they gain little (measured on
the 2-vCPU machine: the bundled model at 1 and 2 threads within 10 % of each other), while two Python
threads each running a half of the frames with one intra-op thread each overlap well (the ops release
the GIL): the bundled network's per-frame latents of a 20-s clip 167 ms against 225 ms. Only work in
which no frame reads another may go through here (the results are then exactly the sequential ones).

While a split runs, its workers set torch's intra-op thread count to 1 (a process-wide setting) and the
caller's count is restored when they finish; ``enabled = False`` runs every split in the calling thread.
Only under ``torch.no_grad()`` (grad mode is per thread): with gradients, the split runs in the caller.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, TypeVar

import torch

R = TypeVar("R")

#: False: every split runs in the calling thread, one range after another (benchmarks compare the two)
enabled = True

_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_PID = 0


def _pool(n: int) -> ThreadPoolExecutor:
    """The workers, made again in a forked child (a data loader's worker): the parent's threads are not
    there, and a pool that believes it has them would never run a task."""
    global _POOL, _POOL_SIZE, _POOL_PID
    if _POOL is None or _POOL_SIZE < n or _POOL_PID != os.getpid():
        _POOL, _POOL_SIZE, _POOL_PID = ThreadPoolExecutor(n, thread_name_prefix="meshret-frames"), n, os.getpid()
    return _POOL


def frame_ranges(total: int, parts: int, most: int | None = None) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` contiguous ranges covering ``range(total)``: ``parts`` near-equal ones,
    more where a range would exceed ``most`` frames (a memory bound), none empty."""
    parts = max(1, min(int(parts), total)) if total else 1
    if most:
        parts = max(parts, -(-total // int(most)))
    bounds = [round(i * total / parts) for i in range(parts + 1)]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a] or [(0, total)]


def map_frame_ranges(fn: Callable[[int, int], R], total: int, threads: int | None = None,
                     most: int | None = None, least: int = 16) -> list[R]:
    """``[fn(a, b) for (a, b) in frame_ranges(...)]``, in order, the ranges run side by side.

    Args:
        fn: the work on frames ``a:b`` (it must read no other frame).
        total: frames. threads: workers (default ``torch.get_num_threads()``; 1: all in this thread).
        most: at most this many frames per call of ``fn``. least: below this many frames per worker,
            the split is not worth the threads and runs here.
    """
    threads = torch.get_num_threads() if threads is None else int(threads)
    if not enabled or threads <= 1 or total < 2 * least or torch.is_grad_enabled():
        return [fn(a, b) for a, b in frame_ranges(total, 1, most)]
    ranges = frame_ranges(total, threads, most)
    before = torch.get_num_threads()
    inference = torch.is_inference_mode_enabled()  # Lightning's validation: its tensors need the same mode

    def one(ab):
        torch.set_num_threads(1)  # this worker's own ops: one intra-op thread (the split is the parallelism)
        # grad mode is per thread: the caller's is off (checked above), and so is the worker's
        with torch.inference_mode() if inference else torch.no_grad():
            return fn(*ab)

    try:
        return list(_pool(threads).map(one, ranges))
    finally:
        torch.set_num_threads(before)
