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
