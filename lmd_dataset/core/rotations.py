"""Batched, differentiable rotation conversions in torch.

Conventions: axis-angle vectors (..., 3) in radians; quaternions (..., 4) as (w, x, y, z);
rotation matrices (..., 3, 3) act on column vectors; the 6-D representation (Zhou et al. 2019)
is the first two **columns** of the matrix, concatenated: ``[R[:, 0], R[:, 1]]``.
Small-angle branches use Taylor series so values and gradients stay finite at angle 0, and
matrix -> quaternion picks the best-conditioned formula so angles near pi are exact.
"""

from __future__ import annotations

import torch

_SMALL = 1e-4


def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: (..., 3) axis-angle -> (..., 3, 3) rotation matrices."""
    sq = (aa * aa).sum(-1, keepdim=True)
    small = sq < _SMALL**2
    theta = torch.sqrt(torch.where(small, torch.ones_like(sq), sq))
    # a = sin(t)/t, b = (1 - cos t)/t^2, with Taylor series near 0.
    a = torch.where(small, 1 - sq / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - sq / 24, (1 - torch.cos(theta)) / (theta * theta))
    x, y, z = aa.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(*aa.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand(k.shape)
    return eye + a[..., None] * k + b[..., None] * (k @ k)


def axis_angle_to_quaternion(aa: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle -> (..., 4) unit quaternions (w, x, y, z) with w >= 0 for angles <= pi."""
    sq = (aa * aa).sum(-1, keepdim=True)
    small = sq < _SMALL**2
    theta = torch.sqrt(torch.where(small, torch.ones_like(sq), sq))
    half_sinc = torch.where(small, 0.5 - sq / 48, torch.sin(theta / 2) / theta)
    w = torch.where(small, 1 - sq / 8, torch.cos(theta / 2))
    return torch.cat([w, aa * half_sinc], -1)


def quaternion_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions (w, x, y, z), any norm -> (..., 3) axis-angle with angle in [0, pi]."""
    q = q / q.norm(dim=-1, keepdim=True)
    q = torch.where(q[..., :1] < 0, -q, q)  # same rotation, angle <= pi
    w, v = q[..., :1], q[..., 1:]
    sq = (v * v).sum(-1, keepdim=True)
    small = sq < _SMALL**2
    n = torch.sqrt(torch.where(small, torch.ones_like(sq), sq))
    angle = 2 * torch.atan2(n, w)
    # angle / n -> 2 / w (1 - n^2 / (3 w^2)) as n -> 0 (w -> 1 there).
    w_safe = torch.where(small, w, torch.ones_like(w))
    factor = torch.where(small, 2 / w_safe - (2.0 / 3.0) * sq / w_safe**3, angle / n)
    return v * factor


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions (w, x, y, z), normalised here -> (..., 3, 3)."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    m = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        -1,
    )  # fmt: skip
    return m.reshape(*q.shape[:-1], 3, 3)


def matrix_to_quaternion(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (w, x, y, z), w >= 0.

    Four candidate formulas are computed and the one with the largest denominator is kept, so
    the result is accurate for every angle including pi.
    """
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    four_sq = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1
    )
    # sqrt with a floor keeps gradients finite on the candidates that are not chosen.
    r = torch.sqrt(four_sq.clamp_min(1e-12))
    cands = torch.stack(
        [
            torch.stack([r[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], -1),
            torch.stack([m21 - m12, r[..., 1] ** 2, m10 + m01, m02 + m20], -1),
            torch.stack([m02 - m20, m10 + m01, r[..., 2] ** 2, m21 + m12], -1),
            torch.stack([m10 - m01, m20 + m02, m21 + m12, r[..., 3] ** 2], -1),
        ],
        -2,
    ) / (2 * r[..., None])
    best = four_sq.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def matrix_to_axis_angle(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) axis-angle, angle in [0, pi]."""
    return quaternion_to_axis_angle(matrix_to_quaternion(m))


def matrix_to_rot6d(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns, ``[R[:, 0], R[:, 1]]``."""
    return torch.cat([m[..., :, 0], m[..., :, 1]], -1)


def rot6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt; any non-degenerate input gives a rotation."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    a2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2 / a2.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], -1)


def axis_angle_to_rot6d(aa: torch.Tensor) -> torch.Tensor:
    return matrix_to_rot6d(axis_angle_to_matrix(aa))


def rot6d_to_axis_angle(d6: torch.Tensor) -> torch.Tensor:
    return matrix_to_axis_angle(rot6d_to_matrix(d6))


def quaternion_slerp(q0: torch.Tensor, q1: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
    """Spherical interpolation of (..., 4) unit quaternions along the shorter arc; t in [0, 1]."""
    t = torch.as_tensor(t, dtype=q0.dtype, device=q0.device)
    if t.dim() < q0.dim():
        t = t.reshape(*t.shape, *([1] * (q0.dim() - t.dim())))
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    omega = torch.acos(dot)
    so = torch.sin(omega)
    near = so < 1e-6
    so_safe = torch.where(near, torch.ones_like(so), so)
    w0 = torch.where(near, 1 - t, torch.sin((1 - t) * omega) / so_safe)
    w1 = torch.where(near, t, torch.sin(t * omega) / so_safe)
    q = w0 * q0 + w1 * q1
    return q / q.norm(dim=-1, keepdim=True)


_AXES = {"X": 0, "Y": 1, "Z": 2}


def _axis_matrix(axis: str, angle: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == "X":
        rows = [one, zero, zero, zero, c, -s, zero, s, c]
    elif axis == "Y":
        rows = [c, zero, s, zero, one, zero, -s, zero, c]
    else:
        rows = [c, -s, zero, s, c, zero, zero, zero, one]
    return torch.stack(rows, -1).reshape(*angle.shape, 3, 3)


def _check_order(order: str) -> str:
    order = order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"Euler order must be a permutation of 'XYZ', got {order!r}")
    return order


def euler_to_matrix(angles: torch.Tensor, order: str = "ZXY") -> torch.Tensor:
    """(..., 3) intrinsic Euler angles in radians -> (..., 3, 3).

    ``order="ZXY"`` means ``R = Rz(angles[..., 0]) @ Rx(angles[..., 1]) @ Ry(angles[..., 2])`` — the
    BVH reading of a channel list ``Zrotation Xrotation Yrotation``.
    """
    order = _check_order(order)
    m = _axis_matrix(order[0], angles[..., 0])
    m = m @ _axis_matrix(order[1], angles[..., 1])
    return m @ _axis_matrix(order[2], angles[..., 2])


def matrix_to_euler(m: torch.Tensor, order: str = "ZXY") -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) intrinsic Euler angles (radians) such that
    ``euler_to_matrix(matrix_to_euler(m, order), order) == m``; middle angle in [-pi/2, pi/2]."""
    order = _check_order(order)
    i, j, k = (_AXES[a] for a in order)
    s = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    mid = torch.asin((s * m[..., i, k]).clamp(-1.0, 1.0))
    first = torch.atan2(-s * m[..., j, k], m[..., k, k])
    last = torch.atan2(-s * m[..., i, j], m[..., i, i])
    return torch.stack([first, mid, last], -1)
