"""The procedural dataset builder: the clips it keeps pass its own checks, recomputed independently."""

import pytest
import torch


@pytest.mark.slow
def test_built_clips_pass_the_builders_checks(tiny_data_root):
    """Every clip the builder kept reaches its contacts and keeps the arms out of the body; the stored
    figure is the penetration metric recomputed here on the stored motion."""
    from meshret.procedural.build import (CHECK_EVERY, MAX_ARM_INSIDE, ProceduralConfig, load_index,
                                          load_procedural_character, load_procedural_clips)
    from meshret.metrics.penetration import penetration
    from meshret.metrics.posing import pose_vertices
    from meshret.motion import Motion

    folder = tiny_data_root / ProceduralConfig(n_characters=4, variations=1).key()
    index = load_index(folder)
    for entry in index["characters"]:
        for d in entry["dropped"]:
            assert d["reason"] in ("contact out of reach", "arm inside the body"), d
        clips = load_procedural_clips(folder, entry["name"])["clips"]
        assert len(clips) == entry["clips"] and clips
        for clip in clips:
            assert clip["goal_error"] <= 1.0 and clip["arm_inside"] < MAX_ARM_INSIDE, (entry["name"], clip["motion"])
    name = index["characters"][0]["name"]
    ch = load_procedural_character(folder, name)
    clip = max(load_procedural_clips(folder, name)["clips"], key=lambda c: c["arm_inside"])
    m = Motion(clip["root"], clip["rotations"], 30.0)
    idx = torch.arange(0, m.num_frames, CHECK_EVERY)
    ratio = penetration(pose_vertices(ch, m.matrices()[idx], m.root[idx]), ch.faces, ch.parts, ch.arm_radius).ratio
    assert float(ratio.max()) == pytest.approx(clip["arm_inside"], abs=1e-6)


class _Stop(Exception):
    pass


def _same(a, b) -> bool:
    """Equal nested dicts/lists of tensors and plain values (a zip archive's bytes name its temporary file)."""
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def test_an_interrupted_build_resumes_with_the_bodies_it_had_not_finished(tmp_path, monkeypatch, capsys):
    """A build stopped after its first body (Ctrl-C, a crash) builds only the rest when run again, and
    its files and index are those of a build that was never interrupted (the real builder, two bodies,
    two actions)."""
    import json

    import meshret.procedural.build as build

    cfg = build.ProceduralConfig(n_characters=2, variations=1, actions=["clap", "hands_on_hips"])
    real, built = build.build_body, []

    def stop_at_second(*job):
        if job[0] == 1:
            raise _Stop
        built.append(job[0])
        return real(*job)

    monkeypatch.setattr(build, "build_body", stop_at_second)
    with pytest.raises(_Stop):
        build.build_procedural(cfg, tmp_path / "a", workers=1, progress=False)
    folder = tmp_path / "a" / cfg.key()
    assert not (folder / "index.json").exists() and built == [0]

    def count(*job):
        built.append(job[0])
        return real(*job)

    monkeypatch.setattr(build, "build_body", count)
    assert build.build_procedural(cfg, tmp_path / "a", workers=1, progress=True) == folder
    assert built == [0, 1]
    assert f"resuming {folder}: 1 of 2 bodies already built" in capsys.readouterr().err

    monkeypatch.setattr(build, "build_body", real)
    fresh = build.build_procedural(cfg, tmp_path / "b", workers=1, progress=False)
    index, fresh_index = (json.loads((f / "index.json").read_text()) for f in (folder, fresh))
    assert index["characters"] == fresh_index["characters"] and len(index["characters"]) == 2
    for sub in ("characters", "clips"):
        for f in sorted((fresh / sub).glob("*.pt")):
            assert _same(torch.load(folder / sub / f.name, weights_only=True), torch.load(f, weights_only=True)), f.name


def test_force_rebuilds_every_body_and_a_damaged_record_is_rebuilt(tmp_path, monkeypatch):
    """``force`` ignores the finished bodies' records; a record that does not parse is built again."""
    import meshret.procedural.build as build

    built = []

    def stub(index, style, shape, cfg, out):
        built.append(index)
        name = build.body_name(index, style)
        for sub in ("characters", "clips"):
            (build.Path(out) / sub / f"{name}.pt").write_bytes(b"")
        return {"name": name, "clips": 1, "dropped": []}

    monkeypatch.setattr(build, "build_body", stub)
    cfg = build.ProceduralConfig(n_characters=3, variations=1)
    folder = build.build_procedural(cfg, tmp_path, workers=1, progress=False)
    assert sorted(built) == [0, 1, 2]
    (folder / "index.json").unlink()
    damaged = sorted((folder / "bodies").glob("*.json"))[1]
    damaged.write_text("{not json")
    build.build_procedural(cfg, tmp_path, workers=1, progress=False)
    assert sorted(built) == [0, 1, 1, 2]
    build.build_procedural(cfg, tmp_path, workers=1, progress=False, force=True)
    assert sorted(built) == [0, 0, 1, 1, 1, 2, 2]


def test_ctrl_c_during_data_make_keeps_the_bodies_built_and_says_how_to_resume(tmp_path, monkeypatch, capsys):
    """Ctrl-C in `meshret data make`: exit code 130, no traceback, a line saying how many bodies are kept
    and that the same command resumes; the bodies finished before it are not built again."""
    import meshret.procedural.build as build
    from meshret.cli.main import main

    built, ctrl_c = [], {"at": 2}

    def stub(index, style, shape, cfg, out):
        if index == ctrl_c["at"]:
            raise KeyboardInterrupt
        built.append(index)
        name = build.body_name(index, style)
        for sub in ("characters", "clips"):
            (build.Path(out) / sub / f"{name}.pt").write_bytes(b"")
        return {"name": name, "style": style, "height": 170.0, "vertices": 10, "clips": 1, "dropped": []}

    monkeypatch.setattr(build, "build_body", stub)
    argv = ["data", "make", "--characters", "3", "--variations", "1", "--root", str(tmp_path), "--workers", "1"]
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert "Traceback" not in err and built == [0, 1]
    assert "stopped with 2 of 3 bodies built" in err and "the same command again builds the rest" in err
    assert err.strip().splitlines()[-1] == "meshret data: interrupted"
    ctrl_c["at"] = None
    assert main(argv) == 0
    assert built == [0, 1, 2]
    assert "(2 bodies built by an earlier, interrupted call)" in capsys.readouterr().out
