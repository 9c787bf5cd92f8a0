"""Teacher pairs (meshret.teacher): which pairs, the refined motion as the items' truth, the disk cache."""

import pytest
import torch

from meshret.data.datamodule import TrainWindows
from meshret.data.library import ClipRecord, MotionLibrary
from meshret.errors import ConfigError
from meshret.teacher import choose_pairs


def _clip(character, motion, source, T=12):
    return ClipRecord(character, motion, torch.zeros(T, 22, 6), torch.zeros(T, 3), source=source)


def test_choose_pairs_leaves_out_performer_excluded_motions_and_other_sources():
    clips = [_clip("A", "m0", "real/a0.bvh"), _clip("B", "m1", "real/b1.bvh"), _clip("A", "held", "real/a2.bvh"),
             _clip("C", "m3", "real/c3.bvh"), _clip("A", "m4", "proc/a4")]
    pairs = choose_pairs(clips, ["A", "B"], ["A", "B", "D"], per_clip=2, exclude_motions=["held"],
                         sources=["real/*"])
    assert {i for i, _ in pairs} == {0, 1}  # not the held-out motion, not C's clip, not the procedural one
    assert all(clips[i].character != t for i, t in pairs)  # never the performer itself
    assert sum(i == 0 for i, _ in pairs) == 2 and len({t for i, t in pairs if i == 0}) == 2
    assert pairs == choose_pairs(clips, ["A", "B"], ["A", "B", "D"], 2, ["held"], sources=["real/*"])  # seeded
    assert len({i for i, _ in choose_pairs(clips, ["A", "B", "C"], ["D"], 1, max_clips=2)}) == 2


def test_train_windows_take_teacher_targets_with_their_motion_as_truth():
    src = ClipRecord("A", "m0", torch.randn(40, 22, 6), torch.randn(40, 3), source="real/a0.bvh")
    taught = ClipRecord("B", "m0", torch.randn(40, 22, 6), torch.randn(40, 3), source="teacher")
    lib = MotionLibrary({"A": None, "B": None, "C": None}, [src], teachers={("real/a0.bvh", "B"): taught})
    names = lib.character_names
    ds = TrainWindows(lib, [0], ["A", "B", "C"], names, window=10, p_same=0.0, length=16, seed=0, p_teacher=1.0)
    for k in range(16):
        item = ds[k]
        assert names[item["tgt"]] == "B" and item["has_gt"]
        start = next(s for s in range(31) if torch.equal(item["q_src"], src.rotations[s:s + 10]))
        assert torch.equal(item["q_gt"], taught.rotations[start:start + 10])  # the same window of the truth
        assert torch.equal(item["root_gt"], taught.root[start:start + 10])
    plain = TrainWindows(lib, [0], ["A", "B", "C"], names, window=10, p_same=0.0, length=64, seed=0)
    assert {names[plain[k]["tgt"]] for k in range(64)} == {"B", "C"}  # p_teacher 0: the usual draw
    assert not any(plain[k]["has_gt"] for k in range(64) if names[plain[k]["tgt"]] == "C")


@pytest.mark.slow
def test_refined_pairs_match_the_refinement_and_come_from_the_cache(tiny_data_root, tmp_path, monkeypatch):
    from meshret.data.library import combined
    from meshret.motion import Motion
    from meshret.retarget import Retargeter

    node = [{"type": "procedural", "n_characters": 4, "variations": 1, "workers": 1, "progress": False}]
    base = combined(node)
    names = base.character_names
    motions = base.motion_names
    teacher = {"type": "refined_pairs", "performers": names[:1], "targets": names[1:3], "per_clip": 1,
               "steps": 2, "max_clips": 1, "exclude_motions": motions[1:], "root": str(tmp_path), "progress": False}
    lib = combined(node + [teacher])
    assert len(lib.clips) == len(base.clips) and len(lib.teachers) == 1  # no new sources, one pair
    (source, target), record = next(iter(lib.teachers.items()))
    clip = next(c for c in lib.clips if c.source == source)
    assert clip.character == names[0] and clip.motion == motions[0] and target in names[1:3]
    assert record.num_frames == clip.num_frames and lib.target_of(clip, target) is record
    direct = Retargeter.copy().retarget(Motion(root=clip.root, rotations=clip.rotations, fps=clip.fps),
                                        lib.characters[clip.character], lib.characters[target], refine=2,
                                        progress=False)
    assert torch.allclose(record.rotations, direct.rotations, atol=1e-5)
    assert not torch.allclose(record.rotations, clip.rotations, atol=1e-3)  # refined, not Copy
    assert len(list(tmp_path.glob("*.pt"))) == 1

    def no_refine(*a, **k):
        raise AssertionError("refined again instead of reading the cache")

    monkeypatch.setattr(Retargeter, "retarget", no_refine)
    again = combined(node + [teacher])
    assert torch.equal(next(iter(again.teachers.values())).rotations, record.rotations)
    with pytest.raises(ConfigError, match="not in the parts before it"):
        combined(node + [{**teacher, "targets": ["Nobody"]}])


def test_teacher_key_changes_with_the_refinement_code(monkeypatch):
    import meshret.teacher as teacher

    class Char:
        def __init__(self, d):
            self.d = d

        def digest(self):
            return self.d

    clip = _clip("A", "m0", "real/a0.bvh")
    key = teacher.teacher_key(clip, Char("a"), Char("b"), 80, {}, True)
    assert key == teacher.teacher_key(clip, Char("a"), Char("b"), 80, {}, True)  # stable
    assert len(teacher.refinement_code_digest()) == 16
    monkeypatch.setattr(teacher, "refinement_code_digest", lambda: "edited-refine")
    assert teacher.teacher_key(clip, Char("a"), Char("b"), 80, {}, True) != key  # edited code: refine again


@pytest.mark.slow
def test_store_base_keeps_copy_through_the_placement_and_items_carry_it(tiny_data_root, tmp_path):
    """``store_base``: the record's ``base_rotations`` is Copy through ``place_arms`` (what a network after
    the placement starts from), and every item then has ``q_base``: that pose's window for the taught
    target, the source's rotations (Copy) for any other."""
    from meshret.data.library import combined
    from meshret.motion import Motion
    from meshret.retarget import Retargeter

    node = [{"type": "procedural", "n_characters": 4, "variations": 1, "workers": 1, "progress": False}]
    names = combined(node).character_names
    stage = {"push": False}
    teacher = {"type": "refined_pairs", "performers": names[:1], "targets": names[1:2], "per_clip": 1, "steps": 1,
               "max_clips": 1, "root": str(tmp_path), "progress": False, "place_arms": stage, "store_base": True}
    lib = combined(node + [teacher])
    (source, target), record = next(iter(lib.teachers.items()))
    clip = next(c for c in lib.clips if c.source == source)
    placed = Retargeter.copy().retarget(Motion(root=clip.root, rotations=clip.rotations, fps=clip.fps),
                                        lib.characters[clip.character], lib.characters[target], progress=False,
                                        place_arms=stage)
    assert lib.has_bases
    torch.testing.assert_close(record.base_rotations, placed.rotations, atol=1e-5, rtol=1e-5)
    names = lib.character_names
    ci = lib.clips.index(clip)
    ds = TrainWindows(lib, [ci], names, names, window=10, p_same=0.0, length=8, seed=0, p_teacher=1.0)
    item = ds[0]
    assert names[item["tgt"]] == target and item["has_base"]
    start = next(s for s in range(clip.num_frames) if torch.equal(item["q_src"], clip.rotations[s:s + 10]))
    assert torch.equal(item["q_base"], record.base_rotations[start:start + 10])
    other = TrainWindows(lib, [ci], names, names, window=10, p_same=1.0, length=4, seed=0)[0]
    assert not other["has_base"] and torch.equal(other["q_base"], other["q_src"])
    with pytest.raises(ConfigError, match="store_base"):
        combined(node + [{**teacher, "place_arms": False}])


def test_p_taught_clip_draws_the_clips_with_teacher_pairs_that_often():
    clips = [ClipRecord("A", f"m{i}", torch.randn(20, 22, 6), torch.randn(20, 3), source=f"real/a{i}.bvh")
             for i in range(10)]
    taught = ClipRecord("B", "m0", torch.randn(20, 22, 6), torch.randn(20, 3), source="teacher")
    lib = MotionLibrary({"A": None, "B": None}, clips, teachers={("real/a0.bvh", "B"): taught})
    names = lib.character_names
    every = TrainWindows(lib, list(range(10)), names, names, window=5, p_same=0.0, length=400, seed=0,
                         p_teacher=1.0, p_taught_clip=0.75)
    share = sum(every[k]["has_gt"]
                for k in range(400)) / 400
    assert 0.7 < share < 0.85  # 0.75 + 0.25 / 10 of the items take the taught clip and its teacher target
    plain = TrainWindows(lib, list(range(10)), names, names, window=5, p_same=0.0, length=400, seed=0, p_teacher=1.0)
    assert sum(plain[k]["has_gt"] for k in range(400)) / 400 < 0.2
