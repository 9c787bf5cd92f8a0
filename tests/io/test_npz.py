import numpy as np
import pytest
import torch

import meshret
from meshret.errors import FileFormatError
from meshret.kinematics import forward_kinematics, skin, skinning_transforms
from meshret.skeleton import CANONICAL_PARENTS
from tests.conftest import mixamo_characters, shared_path


@pytest.mark.parametrize("name", mixamo_characters())
def test_mixamo_character_loads_and_rest_lbs_is_exact(name):
    path = shared_path("mixamo", "characters", f"{name}.npz")
    ch = meshret.load_character(path)
    raw = np.load(path)
    assert ch.num_vertices == raw["rest_vertices"].shape[0]
    assert torch.allclose(ch.skeleton.offsets, torch.tensor(raw["skeleton"]), atol=1e-5)
    assert torch.allclose(ch.weights.sum(1), torch.ones(ch.num_vertices), atol=1e-4)
    assert 80 < ch.height < 260 and 1 < ch.arm_radius < 20
    off = ch.skeleton.offsets
    rot, pos = forward_kinematics(torch.eye(3).expand(22, 3, 3), off[0], off, CANONICAL_PARENTS)
    posed = skin(ch.vertices, ch.weights, *skinning_transforms(rot, pos, ch.rest_joints))
    assert (posed - ch.vertices).abs().max() < 1e-4


def test_bad_npz(tmp_path):
    p = tmp_path / "broken.npz"
    np.savez(p, rest_vertices=np.zeros((3, 3)))
    with pytest.raises(FileFormatError, match="broken.npz.*missing keys"):
        meshret.load_character(p)
    q = tmp_path / "garbage.npz"
    q.write_bytes(b"not a zip")
    with pytest.raises(FileFormatError, match="garbage.npz"):
        meshret.load_character(q)
