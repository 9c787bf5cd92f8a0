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
