"""Atomic writes: every output and cache file is written beside its destination and renamed onto it.

A crash (or an exception in the writer) leaves the destination as it was and no temporary file behind.
The temporary file keeps the destination's suffix, so writers that choose a format by extension
(matplotlib, imageio) work, and the result gets the usual permissions (``mkstemp`` files are private).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def atomic_write(out, write) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``out`` (same suffix), then move it onto ``out``.

    ``write`` may also check the temporary file and raise: nothing is then written.
    """
    out = Path(out)
    folder = out.parent if str(out.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=out.suffix, dir=folder)
    except OSError as exc:
        from .errors import FileFormatError

        why = "does not exist; create it first" if not folder.is_dir() else f"cannot be written ({exc.strerror})"
        raise FileFormatError(out, f"the output folder {str(folder)!r} {why}") from None
    os.close(fd)
    try:
        write(Path(tmp))
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, out)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return out


def atomic_write_text(out, text: str) -> Path:
    """Write ``text`` (UTF-8, ``\\n`` line ends) atomically."""
    return atomic_write(out, lambda p: p.write_text(text, encoding="utf-8", newline="\n"))


def atomic_write_bytes(out, data: bytes) -> Path:
    return atomic_write(out, lambda p: p.write_bytes(data))


def atomic_torch_save(obj, out) -> Path:
    """``torch.save`` atomically."""
    import torch

    return atomic_write(out, lambda p: torch.save(obj, p))
