"""Start ``python -m meshret ...`` in its own process group and SIGKILL the group once a condition holds:
the interrupted-run tests (``test_fit_resume``, ``test_resume_wandb``) share this."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable


def start_meshret(args: list[str], env: dict, cwd) -> subprocess.Popen:
    """``python -m meshret *args`` in a new session (its own process group, so a kill takes the workers too)."""
    return subprocess.Popen([sys.executable, "-m", "meshret", *args], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def kill_when(proc: subprocess.Popen, ready: Callable[[], bool], seconds: float, poll: float = 0.1) -> None:
    """Wait until ``ready()`` is true (checked every ``poll`` s, at most ``seconds`` s), then SIGKILL the
    process group. Fails if the process ended on its own first; never leaves it running."""
    deadline = time.time() + seconds
    try:
        while time.time() < deadline and proc.poll() is None:
            if ready():
                break
            time.sleep(poll)
        assert proc.poll() is None, "the run finished before it could be interrupted"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
