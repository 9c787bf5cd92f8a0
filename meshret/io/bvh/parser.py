"""The BVH parser: a line-aware tokenizer for ``HIERARCHY`` and a vectorised numeric read of ``MOTION``.

Malformed files are reported by line (truncation, unbalanced braces, unknown channels, value counts,
non-numeric or non-finite values); see :mod:`meshret.io.bvh` for why the parser is our own.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ...errors import FileFormatError
from .data import _CHANNEL_LOOKUP, CHANNEL_NAMES, BvhData

_TOKEN = re.compile(r"[{}]|[^\s{}]+")


class _Tokens:
    """Tokens of the hierarchy section with their 1-based line numbers."""

    def __init__(self, lines: list[str], path):
        self.items: list[tuple[str, int]] = []
        for i, line in enumerate(lines):
            for m in _TOKEN.finditer(line):
                self.items.append((m.group(0), i + 1))
        self.pos = 0
        self.path = path
        self.last_line = len(lines)

    def peek(self):
        return self.items[self.pos] if self.pos < len(self.items) else (None, self.last_line)

    def next(self, expected: str):
        if self.pos >= len(self.items):
            raise FileFormatError(self.path, f"line {self.last_line}: the hierarchy ends early; expected {expected}")
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str, context: str):
        tok, line = self.next(f"{word!r} {context}")
        if tok.lower() != word.lower():
            raise FileFormatError(self.path, f"line {line}: expected {word!r} {context}, found {tok!r}")
        return line

    def numbers(self, n: int, what: str) -> np.ndarray:
        out = np.empty(n)
        for k in range(n):
            tok, line = self.next(f"{n} numbers for {what}")
            try:
                out[k] = float(tok)
            except ValueError:
                raise FileFormatError(self.path, f"line {line}: expected {n} numbers for {what}, "
                                                 f"found {tok!r}") from None
            if not np.isfinite(out[k]):
                raise FileFormatError(self.path, f"line {line}: {what} holds {tok!r}; it must be finite")
        return out

    def rest_of_line(self, line: int) -> list[str]:
        """Consume the tokens still on ``line`` (other than braces)."""
        out = []
        while self.pos < len(self.items) and self.items[self.pos][1] == line and self.items[self.pos][0] not in "{}":
            out.append(self.items[self.pos][0])
            self.pos += 1
        return out


def _chain(parents, j):
    """``j`` and its ancestors, innermost first."""
    out = []
    while j >= 0:
        out.append(j)
        j = parents[j]
    return out


def _parse_hierarchy(tok: _Tokens):
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray] = []
    channels: list[list[str]] = []
    end_sites: dict[int, np.ndarray] = {}
    path = tok.path

    first, line = tok.next("'HIERARCHY'")
    if first.upper() != "HIERARCHY":
        raise FileFormatError(path, f"line {line}: expected 'HIERARCHY' at the start of a BVH file, found {first!r}")

    def joint(parent: int, kw_line: int, kind: str):
        name_parts = tok.rest_of_line(kw_line)
        if not name_parts:
            raise FileFormatError(path, f"line {kw_line}: {kind} without a joint name")
        name = " ".join(name_parts)
        j = len(names)
        names.append(name)
        parents.append(parent)
        offsets.append(np.zeros(3))
        channels.append([])
        tok.expect("{", f"to open joint {name!r} (line {kw_line})")
        have_offset = False
        while True:
            if tok.peek()[0] is None:
                open_joints = [names[k] for k in _chain(parents, j)]
                raise FileFormatError(path, f"line {tok.last_line}: the hierarchy ends while joint(s) "
                                            f"{', '.join(map(repr, open_joints))} are still open (joint {name!r} "
                                            f"opened line {kw_line}); the braces are unbalanced")
            word, wline = tok.next(f"'}}' to close joint {name!r} (opened line {kw_line})")
            w = word.upper()
            if w == "OFFSET":
                offsets[j] = tok.numbers(3, f"the OFFSET of {name!r}")
                have_offset = True
            elif w == "CHANNELS":
                cnt_tok, cline = tok.next(f"the channel count of {name!r}")
                try:
                    count = int(cnt_tok)
                except ValueError:
                    raise FileFormatError(path, f"line {cline}: expected the channel count of {name!r}, "
                                                f"found {cnt_tok!r}") from None
                if not 0 <= count <= 6:
                    raise FileFormatError(path, f"line {cline}: joint {name!r} declares {count} channels; "
                                                f"a joint has 0 to 6")
                chans = []
                for _ in range(count):
                    c, cl = tok.next(f"{count} channel names for {name!r}")
                    canon = _CHANNEL_LOOKUP.get(c.lower())
                    if canon is None:
                        raise FileFormatError(path, f"line {cl}: unknown channel {c!r} of joint {name!r} "
                                                    f"(CHANNELS {count} expects {count} names from "
                                                    f"{', '.join(CHANNEL_NAMES)})")
                    if canon in chans:
                        raise FileFormatError(path, f"line {cl}: channel {canon} appears twice on joint {name!r}")
                    chans.append(canon)
                channels[j] = chans
            elif w == "JOINT":
                if not have_offset:
                    raise FileFormatError(path, f"line {wline}: joint {name!r} has no OFFSET before its children")
                joint(j, wline, "JOINT")
            elif w == "END":
                tok.expect("Site", "after 'End'")
                tok.expect("{", f"to open the End Site of {name!r}")
                end_sites[j] = None
                tok.expect("OFFSET", f"in the End Site of {name!r}")
                end_sites[j] = tok.numbers(3, f"the End Site OFFSET of {name!r}")
                tok.expect("}", f"to close the End Site of {name!r}")
            elif word == "}":
                if not have_offset:
                    raise FileFormatError(path, f"line {wline}: joint {name!r} has no OFFSET")
                return
            elif w == "MOTION" or w == "ROOT":
                raise FileFormatError(path, f"line {wline}: found {word!r} while joint {name!r} (line {kw_line}) "
                                            f"is still open; the braces are unbalanced")
            else:
                raise FileFormatError(path, f"line {wline}: unexpected {word!r} in joint {name!r}; expected "
                                            f"OFFSET, CHANNELS, JOINT, End Site or '}}'")

    while True:
        word, line = tok.peek()
        if word is None:
            break
        tok.next("ROOT")
        if word.upper() != "ROOT":
            if word == "}":
                raise FileFormatError(path, f"line {line}: unexpected '}}'; the braces are unbalanced")
            raise FileFormatError(path, f"line {line}: expected 'ROOT' or 'MOTION', found {word!r}")
        joint(-1, line, "ROOT")
    if not names:
        raise FileFormatError(path, "the HIERARCHY section declares no ROOT joint")
    return names, parents, np.array(offsets, dtype=np.float64).reshape(-1, 3), channels, end_sites


def _header_value(lines, k, pattern, what, path):
    """Skip blank lines from ``k``; the next must match ``pattern``. Returns (value string, next index)."""
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k >= len(lines):
        raise FileFormatError(path, f"line {len(lines)}: the file ends before the {what!r} line of the MOTION section")
    m = re.match(pattern, lines[k].strip(), flags=re.IGNORECASE)
    if not m:
        raise FileFormatError(path, f"line {k + 1}: expected {what!r}, found {lines[k].strip()[:60]!r}")
    return m.group(1), k + 1


def _read_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FileFormatError(path, f"cannot read the file ({exc.strerror or exc})") from exc
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def parse_bvh(path) -> BvhData:
    """Read a BVH file as written (hierarchy, channel orders, raw frame values).

    Raises:
        FileFormatError: naming the file, the line and what was expected, for a truncated file, unbalanced
            braces, a missing ``MOTION``/``Frames``/``Frame Time``, unknown channel names, a frame whose
            value count differs from the hierarchy's channel count, non-numeric or NaN values.
    """
    path = Path(path)
    lines = _read_text(path).splitlines()
    motion_line = next((i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION"), None)
    hier_lines = lines if motion_line is None else lines[:motion_line]
    names, parents, offsets, channels, end_sites = _parse_hierarchy(_Tokens(hier_lines, path))
    if motion_line is None:
        raise FileFormatError(path, f"line {len(lines)}: the file ends without a MOTION section "
                                    f"(expected 'MOTION', 'Frames: N', 'Frame Time: t' after the hierarchy)")
    n_str, k = _header_value(lines, motion_line + 1, r"^frames\s*:?\s*(\S+)$", "Frames: N", path)
    try:
        n_frames = int(n_str)
        if n_frames < 0:
            raise ValueError
    except ValueError:
        raise FileFormatError(path, f"line {k}: 'Frames:' must be followed by a frame count, found {n_str!r}") from None
    t_str, k = _header_value(lines, k, r"^frame\s*time\s*:?\s*(\S+)$", "Frame Time: t", path)
    try:
        frame_time = float(t_str)
    except ValueError:
        frame_time = float("nan")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise FileFormatError(path, f"line {k}: 'Frame Time:' must be a positive number of seconds, found {t_str!r}")

    n_chan = sum(len(c) for c in channels)
    frames = _parse_frames(lines, k, n_frames, n_chan, path)
    data = BvhData(names, parents, offsets, channels, end_sites, frames, frame_time, str(path))
    _check_finite(data, k, path)
    return data


def _parse_frames(lines, first, n_frames, n_chan, path) -> np.ndarray:
    rows = []  # (line number, tokens)
    for i in range(first, len(lines)):
        toks = lines[i].split()
        if toks:
            rows.append((i + 1, toks))
    last_line = rows[-1][0] if rows else len(lines)
    for f, (ln, toks) in enumerate(rows):
        if len(toks) != n_chan:
            if f == len(rows) - 1 and len(toks) < n_chan and f < n_frames:
                raise FileFormatError(path, f"line {ln}: the file is truncated: frame {f} has only {len(toks)} of "
                                            f"{n_chan} values and the file ends there ('Frames: {n_frames}' "
                                            f"declared)")
            raise FileFormatError(path, f"line {ln}: frame {f} has {len(toks)} values, the hierarchy declares "
                                        f"{n_chan} channels")
    if len(rows) < n_frames:
        raise FileFormatError(path, f"line {last_line}: the file is truncated: it ends after {len(rows)} of the "
                                    f"{n_frames} frames that 'Frames: {n_frames}' declares")
    if len(rows) > n_frames:
        raise FileFormatError(path, f"line {rows[n_frames][0]}: 'Frames: {n_frames}' declared but the file holds "
                                    f"{len(rows)} frame lines")
    if n_chan == 0 or n_frames == 0:
        return np.zeros((n_frames, n_chan))
    flat = [t for _, toks in rows for t in toks]
    try:
        values = np.array(flat, dtype=np.float64)
    except ValueError:
        for f, (ln, toks) in enumerate(rows):
            for c, t in enumerate(toks):
                try:
                    float(t)
                except ValueError:
                    raise FileFormatError(path, f"line {ln}: frame {f}, value {c + 1}: {t!r} is not a number") from None
        raise  # pragma: no cover - numpy and float() disagree
    return values.reshape(n_frames, n_chan)


def _check_finite(data: BvhData, first_line: int, path) -> None:
    bad = ~np.isfinite(data.frames)
    if not bad.any():
        return
    f, c = (int(v) for v in np.argwhere(bad)[0])
    starts = data.channel_starts
    j = max(i for i, s in enumerate(starts) if s <= c and len(data.channels[i]) > c - s)
    chan = data.channels[j][c - starts[j]]
    kind = "rotation" if chan.endswith("rotation") else "position"
    val = data.frames[f, c]
    what = "NaN" if np.isnan(val) else "infinite"
    raise FileFormatError(path, f"{what} {kind} in frame {f}, joint {data.names[j]!r} (channel {chan}); "
                                f"every channel value must be finite")
