"""Unpaired real clips put on a performer (``put_on_performer``, the ``bvh_clips`` dataset), on the real
CMU BVH and Mixamo characters of ``../shared/data``."""

import shutil
import warnings

import pytest
import torch

from tests.conftest import shared_path


@pytest.fixture(scope="module")
def mousey():
    import meshret

    return meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))


def _clip():
    import meshret

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return meshret.load_motion(shared_path("bvh", "cmu", "xia_neutral_01_000.bvh"))


def test_a_clip_put_on_a_performer_stands_at_its_hip_height_with_its_rotations(mousey):
    from meshret.data.library import put_on_performer
    from meshret.io.rest_align import align_to_character

    clip = _clip()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        aligned = align_to_character(clip, mousey).resample(30.0)
        put = put_on_performer(clip, mousey)
    assert put.fps == 30.0 and put.num_frames == aligned.num_frames
    assert abs(put.num_frames - clip.num_frames * 30 / clip.fps) <= 2  # 120 fps in, 30 out
    assert torch.equal(put.rotations, aligned.rotations)
    rest_hip = float(mousey.rest_joints[0, 1] - mousey.rest_joints[:, 1].min())
    assert float(put.root[:, 1].median()) == pytest.approx(rest_hip, rel=1e-5)
    scale = put.root / aligned.root  # one factor on all three axes: the path keeps its shape
    assert torch.allclose(scale[aligned.root.abs() > 1.0], scale[0, 1].expand(int((aligned.root.abs() > 1.0).sum())),
                          rtol=1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        first = put_on_performer(clip, mousey, max_frames=20)
    assert first.num_frames == 20 and torch.equal(first.rotations, aligned.rotations[:20])
    assert float(first.root[:, 1].median()) == pytest.approx(rest_hip, rel=1e-5)  # scaled on the frames kept


def test_bvh_clips_puts_each_file_on_a_listed_performer(tmp_path, mousey):
    from meshret.data.library import bvh_clips, put_on_performer
    from meshret.errors import FileFormatError

    for name in ("a.bvh", "b.bvh"):
        shutil.copy(shared_path("bvh", "cmu", "xia_neutral_01_000.bvh"), tmp_path / name)
    lib = bvh_clips(str(tmp_path), ["Mousey"], {"Mousey": mousey}, max_frames=24)
    assert [c.motion for c in lib.clips] == ["a", "b"] and {c.character for c in lib.clips} == {"Mousey"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = put_on_performer(_clip(), mousey, max_frames=24)
    assert torch.equal(lib.clips[0].rotations, expected.rotations)
    assert torch.equal(lib.clips[0].root, expected.root)
    with pytest.raises(FileFormatError, match="Nobody"):
        bvh_clips(str(tmp_path), ["Nobody"], {"Mousey": mousey})
