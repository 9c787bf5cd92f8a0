"""Progress for long work: a tqdm bar on a terminal, a plain line every few seconds off one.

Off a terminal (a log file, CI, a notebook's captured stderr) a bar's carriage returns make one
unreadable line, and tqdm's own ``disable`` makes the work silent. :func:`progress_bar` picks per
stream: on a TTY it is ``tqdm.auto.tqdm``; otherwise a small object with the same ``for``/``update``/
``set_postfix``/``set_postfix_str``/``close`` interface that prints ``desc: n/total (p %), E s elapsed,
~R s left`` at most every ``every`` seconds, and once at the end.
"""

from __future__ import annotations

import sys
import time

#: Seconds between two progress lines off a terminal.
LINE_EVERY_S = 5.0


class LineProgress:
    """tqdm's interface, printing a line at most every ``every`` seconds (and one at the end)."""

    def __init__(self, iterable=None, total=None, desc: str = "", every: float = LINE_EVERY_S, file=None, unit="it",
                 initial: int = 0, **_):
        self.iterable, self.desc, self.every, self.file, self.unit = iterable, desc, every, file or sys.stderr, unit
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)
        # initial: work done before this bar (a resumed build); the time left is paced on the rest
        self.total, self.n, self.initial, self.postfix = total, initial, initial, ""
        self.t0 = self._last = time.monotonic()
        self._closed, self._printed = False, None

    def __iter__(self):
        for x in self.iterable:
            yield x
            self.update(1)
        self.close()

    def __len__(self):
        return self.total or 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _line(self) -> str:
        el = time.monotonic() - self.t0
        if self.total:
            done = self.n - self.initial
            left = el / done * (self.total - self.n) if done else float("nan")
            s = f"{self.desc}: {self.n}/{self.total} {self.unit} ({100 * self.n / self.total:.0f} %), {el:.0f} s elapsed"
            s += f", ~{left:.0f} s left" if done and self.n < self.total else ""
        else:
            s = f"{self.desc}: {self.n} {self.unit}, {el:.0f} s elapsed"
        return s + (f" [{self.postfix}]" if self.postfix else "")

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self._last >= self.every:
            self._last = now
            self._print()

    def set_postfix(self, values=None, refresh=True, **kw) -> None:
        values = {**(values or {}), **kw}
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def set_postfix_str(self, s: str = "", refresh=True) -> None:
        self.postfix = str(s)

    def set_description(self, desc: str, refresh=True) -> None:
        self.desc = desc

    def write(self, s: str, file=None) -> None:
        print(s, file=file or self.file, flush=True)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if time.monotonic() - self.t0 >= self.every and self._printed != self.n:  # short work stays quiet
                self._print()

    def _print(self) -> None:
        self._printed = self.n
        print(self._line(), file=self.file, flush=True)


def progress_bar(iterable=None, *, total=None, desc: str = "", disable: bool = False, file=None, **kwargs):
    """A progress bar: tqdm on a terminal, :class:`LineProgress` off one; ``disable`` silences both."""
    stream = file or sys.stderr
    if disable:
        from tqdm.auto import tqdm

        return tqdm(iterable, total=total, desc=desc, disable=True, **kwargs)
    if getattr(stream, "isatty", lambda: False)():
        from tqdm.auto import tqdm

        return tqdm(iterable, total=total, desc=desc, file=stream, **kwargs)
    return LineProgress(iterable, total=total, desc=desc, file=stream, **kwargs)
