"""The fast quaternion rotation agrees with ManiSkill's generic one."""

from __future__ import annotations

import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply

from ms_rcgrasp.rotations import conjugate, rotate, rotate_vectors


def test_rotate_matches_maniskill_quaternion_apply():
    torch.manual_seed(0)
    q = torch.nn.functional.normalize(torch.randn(64, 4), dim=-1)
    v = torch.randn(64, 3)
    torch.testing.assert_close(rotate(q, v), quaternion_apply(q, v), atol=1e-5, rtol=1e-5)


def test_conjugate_undoes_the_rotation():
    q = torch.nn.functional.normalize(torch.randn(8, 4), dim=-1)
    v = torch.randn(8, 3)
    torch.testing.assert_close(rotate(conjugate(q), rotate(q, v)), v, atol=1e-5, rtol=1e-5)


def test_rotate_vectors_broadcasts_k_vectors_over_b_quaternions():
    q = torch.tensor([[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]])  # half turn about z, identity
    out = rotate_vectors(q, torch.eye(3))
    assert out.shape == (2, 3, 3)
    torch.testing.assert_close(out[0], torch.diag(torch.tensor([-1.0, -1.0, 1.0])), atol=1e-6, rtol=0)
    torch.testing.assert_close(out[1], torch.eye(3))
