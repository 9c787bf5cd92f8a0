"""Every row of the README's bad-input table through the real CLI (``meshret.cli.main.main``): exit code
2, one line on stderr naming the file or key and what was expected, no traceback, no output file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

from meshret.cli.main import main
from tests.test_partial_rigs import DAZ_FULL, write_rig_bvh


@pytest.fixture
def good_bvh(tmp_path):
    return write_rig_bvh(tmp_path / "good.bvh", DAZ_FULL, frames=6)


def _lines(text):
    return [ln for ln in text.splitlines() if ln.strip()]


def _retarget(motion, out, source="none.npz", ckpt="none", extra=()):
    return ["retarget", "--ckpt", str(ckpt), "--motion", str(motion), "--source", str(source), "--target",
            str(source), "--out", str(out), *extra]


def _out(tmp):
    return tmp / "out" / "o.bvh"


def _write(tmp, name, content) -> Path:
    """``tmp/name`` holding ``content`` (bytes or text)."""
    path = tmp / name
    (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    return path


def _edited_bvh(tmp, good, name, edit) -> Path:
    """A copy of the good BVH whose lines ``edit(lines)`` changed in place."""
    lines = Path(good).read_text().splitlines()
    edit(lines)
    return _write(tmp, name, "\n".join(lines) + "\n")


def case_truncated_bvh(tmp, good):
    text = Path(good).read_text()
    return _retarget(_write(tmp, "truncated.bvh", text[: text.index("MOTION") - 30]), _out(tmp)), "truncated.bvh"


def case_short_rows(tmp, good):
    def drop_four_values(lines):
        lines[-2] = " ".join(lines[-2].split()[:-4])

    return _retarget(_edited_bvh(tmp, good, "short_rows.bvh", drop_four_values), _out(tmp)), "short_rows.bvh"


def case_empty_file(tmp, good):
    return _retarget(_write(tmp, "empty.bvh", ""), _out(tmp)), "empty.bvh"


def case_random_bytes_glb(tmp, good):
    bad = _write(tmp, "random.glb", np.random.default_rng(0).bytes(2000))
    return _retarget(good, _out(tmp), source=bad), "random.glb"


def case_glb_without_skin(tmp, good):
    import trimesh

    bad = tmp / "noskin.glb"
    trimesh.creation.box().export(bad)
    return _retarget(good, _out(tmp), source=bad), "noskin.glb"


def case_npz_missing_key(tmp, good):
    bad = tmp / "nokey.npz"
    np.savez(bad, rest_vertices=np.zeros((3, 3), np.float32), rest_faces=np.zeros((1, 3), np.int32))
    return _retarget(good, _out(tmp), source=bad), "nokey.npz"


def case_nan_in_a_frame(tmp, good):
    def nan_in_sixth_value(lines):
        vals = lines[-3].split()
        vals[5] = "nan"
        lines[-3] = " ".join(vals)

    return _retarget(_edited_bvh(tmp, good, "nan.bvh", nan_in_sixth_value), _out(tmp)), "nan.bvh"


def case_unmappable_rig(tmp, good):
    rig = [("root", None, (0, 90, 0)), ("a", "root", (0, 10, 0)), ("b", "a", (0, 10, 0))]
    bad = write_rig_bvh(tmp / "unmappable.bvh", rig, frames=3)
    return _retarget(bad, _out(tmp)), "unmappable.bvh"


def case_recipe_typo(tmp, good):
    return ["fit", "recipe=quickstart", "feild.L=4", f"run_dir={tmp / 'out'}"], "feild"


def case_unknown_recipe(tmp, good):
    return ["fit", "recipe=quikstart", f"run_dir={tmp / 'out'}"], "quikstart"


def case_random_checkpoint(tmp, good):
    bad = _write(tmp, "random.ckpt", np.random.default_rng(1).bytes(5000))
    return _retarget(good, _out(tmp), ckpt=bad), "random.ckpt"


def case_foreign_checkpoint(tmp, good):
    import torch

    bad = tmp / "foreign.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, bad)
    return _retarget(good, _out(tmp), ckpt=bad), "foreign.ckpt"


def case_missing_output_folder(tmp, good):
    return _retarget(good, tmp / "out" / "missing" / "o.bvh"), "missing"


def case_unknown_output_extension(tmp, good):
    return _retarget(good, tmp / "out" / "o.fbx"), "o.fbx"


def case_negative_refine(tmp, good):
    return _retarget(good, _out(tmp), extra=["--refine", "-5"]), "--refine"


def case_plugin_raising_on_import(tmp, good):
    (tmp / "broken_plugin.py").write_text("raise RuntimeError('this plugin is broken')\n")
    return ["fit", "recipe=quickstart", "plugins=[broken_plugin]", f"run_dir={tmp / 'out'}"], "broken_plugin"


CASES = {name[5:]: fn for name, fn in dict(globals()).items() if name.startswith("case_")}


@pytest.mark.parametrize("row", sorted(CASES))
def test_bad_input_row(row, good_bvh, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.syspath_prepend(str(tmp_path))
    argv, named = CASES[row](tmp_path, good_bvh)
    capsys.readouterr()
    code = main(argv)
    cap = capsys.readouterr()
    err = _lines(cap.err)
    assert code == 2, (cap.out, cap.err)
    assert len(err) == 1, err
    assert "Traceback" not in cap.err and "Traceback" not in cap.out
    assert err[0].startswith(f"meshret {argv[0]}: error: ")
    assert named in err[0]
    assert not any(out.rglob("*")), list(out.rglob("*"))  # nothing written, no temporary file left


def test_read_only_output_folder(good_bvh, tmp_path, capsys, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    if os.access(ro, os.W_OK):  # root writes anywhere: make the folder refuse as a read-only one does
        real = tempfile.TemporaryFile

        def refuse(*a, dir=None, **k):
            if dir is not None and Path(dir) == ro:
                raise PermissionError(13, "Permission denied", str(dir))
            return real(*a, dir=dir, **k)

        monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    try:
        code = main(_retarget(good_bvh, ro / "o.bvh"))
        cap = capsys.readouterr()
        err = _lines(cap.err)
        assert code == 2 and len(err) == 1 and "Traceback" not in cap.err
        assert "ro" in err[0] and "cannot be written" in err[0]
        assert not any(ro.iterdir())
    finally:
        ro.chmod(0o755)


def test_atomic_write_into_a_read_only_folder_is_a_clean_error(tmp_path, monkeypatch):
    from meshret.atomic import atomic_write_text
    from meshret.errors import FileFormatError

    def refuse(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(FileFormatError, match="cannot be written"):
        atomic_write_text(tmp_path / "x.txt", "hello")
    with pytest.raises(FileFormatError, match="does not exist"):
        atomic_write_text(tmp_path / "nope" / "x.txt", "hello")


def test_warnings_print_as_one_plain_line(capsys):
    import warnings

    from meshret.cli.main import plain_warning

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        saved = warnings.showwarning
        warnings.showwarning = plain_warning
        try:
            warnings.warn("a renormalised\nskin", UserWarning)
        finally:
            warnings.showwarning = saved
    err = capsys.readouterr().err
    assert err == "meshret: warning: a renormalised skin\n"
