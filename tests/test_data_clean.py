"""``meshret data clean``: the dataset folders an older generator left in the cache are listed, and removed
only with ``--yes``; current, unknown and foreign folders are never touched."""

from __future__ import annotations

import json

from meshret.cli.main import main
from meshret.procedural.build import GENERATOR_VERSION, load_index
from meshret.procedural.stale import cached_datasets


def dataset(root, name, version=None, finished=True, payload=1000):
    """A fake ``procedural-v*`` folder: its index (finished) or build record naming ``version``, and a
    ``payload``-byte character file."""
    folder = root / name
    (folder / "characters").mkdir(parents=True)
    (folder / "characters" / "body.pt").write_bytes(b"x" * payload)
    if version is not None:
        record = {"generator_version": version, "config": {"n_characters": 4, "variations": 1}}
        (folder / ("index.json" if finished else "build.json")).write_text(json.dumps(record))
    return folder


def test_only_folders_of_another_generator_version_are_removed(tmp_path, capsys):
    root = tmp_path / "cache"
    current = dataset(root, "procedural-v1-s0-aaaa", GENERATOR_VERSION, payload=3 * 2**20)
    old = dataset(root, "procedural-v1-s0-bbbb", "1.00000000", payload=5 * 2**20)
    old_unfinished = dataset(root, "procedural-v1-s0-cccc", "1.00000000", finished=False, payload=2**20)
    resumable = dataset(root, "procedural-v1-s0-dddd", GENERATOR_VERSION, finished=False)
    unknown = dataset(root, "procedural-v1-s0-eeee", None)
    foreign = dataset(root, "my-notes", "1.00000000")
    (root / "procedural-v1-file").write_text("not a folder")

    status = {d.path.name: (d.status, d.finished) for d in cached_datasets(root)}
    assert status == {"procedural-v1-s0-aaaa": ("current", True), "procedural-v1-s0-bbbb": ("stale", True),
                      "procedural-v1-s0-cccc": ("stale", False), "procedural-v1-s0-dddd": ("current", False),
                      "procedural-v1-s0-eeee": ("unknown", False)}

    assert main(["data", "clean", "--root", str(root)]) == 0  # lists only
    out = capsys.readouterr().out
    assert "2 dataset folders" in out and "6 MB" in out and "nothing removed" in out
    assert "procedural-v1-s0-bbbb (4 bodies x 1 variations, generator 1.00000000, 5 MB)" in out
    assert "unfinished" in out and "kept (current)" in out
    assert all(p.exists() for p in (current, old, old_unfinished, resumable, unknown, foreign))

    assert main(["data", "clean", "--root", str(root), "--yes"]) == 0
    out = capsys.readouterr().out
    assert "removed 2 folders, 6 MB freed" in out
    assert not old.exists() and not old_unfinished.exists()
    assert all(p.exists() for p in (current, resumable, unknown, foreign, root / "procedural-v1-file"))

    assert main(["data", "clean", "--root", str(root), "--yes"]) == 0
    assert "no stale dataset folders" in capsys.readouterr().out


def test_a_real_build_records_its_version_and_is_current(tiny_data_root):
    folders = [d for d in cached_datasets(tiny_data_root) if d.finished]
    assert folders and all(d.status == "current" for d in folders)
    for d in folders:
        assert load_index(d.path)["generator_version"] == GENERATOR_VERSION
        assert json.loads((d.path / "build.json").read_text())["generator_version"] == GENERATOR_VERSION
        assert d.size > 10_000


def test_a_root_that_is_a_file_is_one_line_and_exit_2(tmp_path, capsys):
    f = tmp_path / "cache.txt"
    f.write_text("x")
    assert main(["data", "clean", "--root", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--root" in err and "Traceback" not in err
    assert f.read_text() == "x"
    assert main(["data", "clean", "--root", str(tmp_path / "missing")]) == 0  # nothing cached yet: nothing to do
