"""``meshret data clean``: the dataset folders an older generator left in the cache are listed, and removed
only with ``--yes``; current, unknown and foreign folders are never touched. The sensor cache's files of
another version go the same way, ``--sensors --yes`` removes all its sensor sets and grids, and other files
there are never touched."""

from __future__ import annotations

import json

import pytest

from meshret import body_sdf
from meshret.cli.main import main
from meshret.procedural.build import GENERATOR_VERSION, load_index
from meshret.procedural.stale import cached_datasets
from meshret.sensor_cache import cached_sensor_files
from meshret.sensors import scs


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


DIGEST, LAYOUT, RULE = "01ef9c1174b44dc6", "paper-d1a6f146e2", "t0.1nlsx"
OLD_SENSORS, OLD_GRID = "scs-1", body_sdf.VERSION - 1  # versions before this code's


@pytest.fixture
def sensor_cache(tmp_path, monkeypatch):
    """A sensor cache of fake files of every kind (sizes in MiB), and its folder as $MESHRET_CACHE."""
    assert OLD_SENSORS != scs.VERSION
    folder = tmp_path / "sensors"
    (folder / "old").mkdir(parents=True)
    files = {"current set": (f"{DIGEST}-{LAYOUT}-{RULE}-{scs.VERSION}.pt", 1),
             "stale set": (f"{DIGEST}-my-layout-0123456789-t1e-05nlsxf-{OLD_SENSORS}.pt", 3),
             "current grid": (f"bodysdf-{DIGEST}-1-{body_sdf.VERSION}.pt", 1),
             "stale grid": (f"bodysdf-{DIGEST}-0.5-{OLD_GRID}.pt", 2),
             "foreign": ("notes.pt", 1), "write in progress": (f".bodysdf-{DIGEST}-1-{body_sdf.VERSION}.x1y2.pt", 1),
             "text": ("README.txt", 1), "in a subfolder": (f"old/{DIGEST}-{LAYOUT}-{RULE}-{OLD_SENSORS}.pt", 1)}
    paths = {}
    for what, (name, mib) in files.items():
        paths[what] = folder / name
        paths[what].write_bytes(b"x" * (mib * 2**20))
    monkeypatch.setenv("MESHRET_CACHE", str(folder))
    return paths


def test_sensor_cache_files_are_classified_by_their_version(sensor_cache):
    folder = sensor_cache["current set"].parent
    found = {f.path: (f.kind, f.status) for f in cached_sensor_files(folder)}
    assert found == {sensor_cache["current set"]: ("sensors", "current"), sensor_cache["stale set"]: ("sensors", "stale"),
                     sensor_cache["current grid"]: ("body_sdf", "current"),
                     sensor_cache["stale grid"]: ("body_sdf", "stale"),
                     sensor_cache["foreign"]: ("unknown", "foreign"),
                     sensor_cache["write in progress"]: ("unknown", "foreign")}
    assert {f.size for f in cached_sensor_files(folder) if f.status == "stale"} == {2 * 2**20, 3 * 2**20}
    assert cached_sensor_files(folder / "missing") == []


def test_only_stale_sensor_cache_files_are_removed_and_sensors_removes_every_one(sensor_cache, tmp_path, capsys):
    folder, root = sensor_cache["current set"].parent, tmp_path / "data"
    assert main(["data", "clean", "--root", str(root)]) == 0  # lists only
    out = capsys.readouterr().out
    assert "no stale dataset folders" in out
    assert (f"sensor cache {folder}: 4 files, 7 MB (2 sensor sets, 2 body distance grids); 2 stale, 5 MB" in out
            and "2 other .pt files left alone" in out)
    assert "`meshret data clean --yes` removes the 2 stale sensor-cache files, 5 MB" in out
    assert all(p.exists() for p in sensor_cache.values())

    assert main(["data", "clean", "--root", str(root), "--sensors"]) == 0  # still lists only
    out = capsys.readouterr().out
    assert "`meshret data clean --sensors --yes` removes the 4 sensor-cache files, 7 MB" in out and "recomputed" in out
    assert all(p.exists() for p in sensor_cache.values())

    assert main(["data", "clean", "--root", str(root), "--yes"]) == 0
    out = capsys.readouterr().out
    assert "removed 2 stale sensor-cache files, 5 MB freed" in out
    gone = {"stale set", "stale grid"}
    assert not any(sensor_cache[w].exists() for w in gone)
    assert all(p.exists() for w, p in sensor_cache.items() if w not in gone)

    assert main(["data", "clean", "--root", str(root), "--yes"]) == 0
    out = capsys.readouterr().out
    assert "2 files, 2 MB (1 sensor sets, 1 body distance grids); 0 stale, 0 MB" in out and "removed" not in out

    assert main(["data", "clean", "--root", str(root), "--sensors", "--yes"]) == 0
    out = capsys.readouterr().out
    assert "removed 2 sensor-cache files, 2 MB freed (each is recomputed from its character on next use" in out
    gone |= {"current set", "current grid"}
    assert not any(sensor_cache[w].exists() for w in gone)
    assert all(p.exists() for w, p in sensor_cache.items() if w not in gone)  # foreign, the subfolder's file
    assert (folder / "old").is_dir()


def test_a_sensor_cache_that_is_a_file_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    f = tmp_path / "sensors.pt"
    f.write_text("x")
    monkeypatch.setenv("MESHRET_CACHE", str(f))
    root = tmp_path / "data"
    old = dataset(root, "procedural-v1-s0-bbbb", "1.00000000")
    assert main(["data", "clean", "--root", str(root), "--yes"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(f) in err and "MESHRET_CACHE" in err and "Traceback" not in err
    assert f.read_text() == "x" and old.exists()  # checked before anything is removed


def test_real_sensors_and_grid_are_current(tmp_path, monkeypatch):
    from meshret.procedural.bodies import make_character

    monkeypatch.setenv("MESHRET_CACHE", str(tmp_path))
    monkeypatch.setattr(body_sdf, "_MEMORY", {})  # written to disk, not found in memory
    scs.clear_memory_cache()
    ch = make_character("average", seed=0, resolution=40)
    scs.extract_sensors(ch)
    body_sdf.body_sdf(ch, voxel=4.0)
    found = cached_sensor_files(tmp_path)
    assert sorted((f.kind, f.status) for f in found) == [("body_sdf", "current"), ("sensors", "current")]
    assert all(f.path.name.startswith((ch.digest(), f"bodysdf-{ch.digest()}")) and f.size > 1000 for f in found)
    scs.clear_memory_cache()
