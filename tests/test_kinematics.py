import math

import roma
import torch

from meshret.kinematics import (expand_points, forward_kinematics, lbs_points, orthonormalize_frames, skin,
                                skinning_transforms)
from meshret.skeleton import CANONICAL_PARENTS


def _chain():
    parents = [-1, 0, 1]
    offsets = torch.tensor([[0.0, 10.0, 0.0], [0.0, 5.0, 0.0], [0.0, 5.0, 0.0]])
    return parents, offsets


def test_fk_analytic_rotation():
    parents, offsets = _chain()
    R = torch.eye(3).repeat(1, 3, 1, 1)
    R[0, 1] = roma.rotvec_to_rotmat(torch.tensor([0.0, 0.0, math.pi / 2]))  # joint 1 turns 90° about Z
    rot, pos = forward_kinematics(R, torch.tensor([[0.0, 10.0, 0.0]]), offsets, parents)
    assert torch.allclose(pos[0, 2], torch.tensor([-5.0, 15.0, 0.0]), atol=1e-5)


def test_lbs_matches_per_vertex_blend():
    torch.manual_seed(0)
    N, V = 22, 50
    offsets = torch.randn(N, 3) * 10
    R = roma.random_rotmat((4, N))
    root = torch.randn(4, 3)
    rot, pos = forward_kinematics(R, root, offsets, CANONICAL_PARENTS)
    rest_rot, rest_pos = forward_kinematics(torch.eye(3).expand(N, 3, 3), offsets[0], offsets, CANONICAL_PARENTS)
    A_R, A_t = skinning_transforms(rot, pos, rest_pos)
    x = torch.randn(V, 3) * 20
    w = torch.rand(V, N).softmax(-1)
    fast = lbs_points(expand_points(x, w), A_R, A_t)
    M = torch.einsum("vn,bnij->bvij", w, A_R)  # the slow reference: blend a matrix per vertex
    t = torch.einsum("vn,bni->bvi", w, A_t)
    slow = torch.einsum("bvij,vj->bvi", M, x) + t
    assert torch.allclose(fast, slow, atol=1e-3)


def test_rest_pose_skinning_is_identity():
    torch.manual_seed(1)
    N = 22
    offsets = torch.randn(N, 3) * 10
    rot, pos = forward_kinematics(torch.eye(3).expand(N, 3, 3), offsets[0], offsets, CANONICAL_PARENTS)
    A_R, A_t = skinning_transforms(rot, pos, pos)
    x = torch.randn(100, 3)
    assert torch.allclose(skin(x, torch.rand(100, N).softmax(-1), A_R, A_t), x, atol=1e-5)


def test_orthonormalize_frames_right_handed():
    f = torch.randn(10, 3, 3)
    o = orthonormalize_frames(f)
    eye = torch.eye(3).expand(10, 3, 3)
    assert torch.allclose(o @ o.transpose(-1, -2), eye, atol=1e-5)
    assert torch.allclose(torch.linalg.det(o), torch.ones(10), atol=1e-5)
