"""Batched quaternion helpers for the per-step hot path (quaternions in wxyz order).

ManiSkill's `quaternion_apply` goes through two generic quaternion products; the closed form
v' = v + 2w (u x v) + 2 u x (u x v) (u the vector part) does the same with two cross products and
is several times cheaper on small CPU batches, where it runs several times per env step.
"""

from __future__ import annotations

import numpy as np
import torch


def rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v [..., 3] by unit quaternions q [..., 4] (broadcasting)."""
    w, u = q[..., :1], q[..., 1:]
    uv = torch.linalg.cross(u.expand_as(v), v, dim=-1)
    return v + 2.0 * (w * uv + torch.linalg.cross(u.expand_as(v), uv, dim=-1))


def rotate_vectors(quaternions: torch.Tensor, vectors: np.ndarray | torch.Tensor) -> torch.Tensor:
    """Rotate K local vectors [K, 3] by each of the quaternions [..., 4]: [..., K, 3]."""
    v = torch.as_tensor(vectors, dtype=quaternions.dtype, device=quaternions.device)
    return rotate(quaternions[..., None, :], v.expand(*quaternions.shape[:-1], -1, -1))


def conjugate(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


def rotation_6d(q: torch.Tensor) -> torch.Tensor:
    """[..., 4] unit quaternions (wxyz) -> [..., 6]: the first two columns of their rotation
    matrices (Zhou et al., CVPR 2019). Continuous in the rotation and the same for q and -q, where
    a quaternion sign convention such as the pose state's w >= 0 jumps: a cup turned 179 and 181
    degrees about z has z components +1 and -1 there."""
    from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

    identity = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=q.dtype, device=q.device)
    # all-zero rows (the padding of batched demo segments) would divide by their norm: identity there
    matrix = quaternion_to_matrix(torch.where((q * q).sum(-1, keepdim=True) > 1e-12, q, identity))
    return torch.cat([matrix[..., :, 0], matrix[..., :, 1]], dim=-1)
