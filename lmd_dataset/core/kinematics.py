"""Forward kinematics of the SMPL 24-joint skeleton (y-up, metres), differentiable in torch."""

from __future__ import annotations

import numpy as np
import torch

from .rotations import axis_angle_to_matrix
from .skeleton import NUM_JOINTS, PARENTS, REST_OFFSETS


def _local_matrices(rotations: torch.Tensor) -> torch.Tensor:
    if rotations.shape[-2:] == (3, 3) and rotations.shape[-3] == NUM_JOINTS:
        return rotations
    if rotations.shape[-2:] == (NUM_JOINTS, 3):
        return axis_angle_to_matrix(rotations)
    raise ValueError(
        f"rotations must be (..., {NUM_JOINTS}, 3) axis-angle or (..., {NUM_JOINTS}, 3, 3) matrices, "
        f"got shape {tuple(rotations.shape)}"
    )


def global_rotations(rotations: torch.Tensor) -> torch.Tensor:
    """Local joint rotations (..., 24, 3) axis-angle or (..., 24, 3, 3) -> world rotations (..., 24, 3, 3)."""
    local = _local_matrices(rotations)
    out = [local[..., 0, :, :]]
    for j in range(1, NUM_JOINTS):
        out.append(out[PARENTS[j]] @ local[..., j, :, :])
    return torch.stack(out, -3)


def forward_kinematics(
    rotations: torch.Tensor, trans: torch.Tensor, offsets: torch.Tensor | None = None
) -> torch.Tensor:
    """Joint positions (..., 24, 3) in metres, y-up.

    Args:
        rotations: local joint rotations, (..., 24, 3) axis-angle or (..., 24, 3, 3) matrices;
            joint 0 is the global orientation.
        trans: (..., 3) world position of the pelvis (joint 0).
        offsets: optional (24, 3) or (..., 24, 3) rest offsets from each joint's parent; defaults
            to the mean SMPL body (``skeleton.REST_OFFSETS``).
    """
    local = _local_matrices(rotations)
    if trans.shape[-1] != 3 or trans.shape[:-1] != local.shape[:-3]:
        raise ValueError(
            f"trans must be (..., 3) matching rotations' batch shape {tuple(local.shape[:-3])}, "
            f"got {tuple(trans.shape)}"
        )
    if offsets is None:
        offsets = torch.as_tensor(REST_OFFSETS, dtype=local.dtype, device=local.device)
    offsets = offsets.to(local.dtype)
    glob = [local[..., 0, :, :]]
    pos = [trans]
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        off = offsets[..., j, :]
        pos.append(pos[p] + (glob[p] @ off.unsqueeze(-1)).squeeze(-1))
        glob.append(glob[p] @ local[..., j, :, :])
    return torch.stack(pos, -2)


def smpl_to_joints(poses, trans):
    """SMPL parameters (..., T, 72), (..., T, 3) -> joint positions (..., T, 24, 3).

    numpy in, numpy out; a torch tensor in, a tensor out (differentiable).
    """
    was_np = not isinstance(poses, torch.Tensor)
    p = torch.as_tensor(np.asarray(poses)) if was_np else poses
    t = torch.as_tensor(np.asarray(trans)) if not isinstance(trans, torch.Tensor) else trans
    mats = axis_angle_to_matrix(p.reshape(*p.shape[:-1], NUM_JOINTS, 3))
    joints = forward_kinematics(mats, t.to(p.dtype))
    return joints.detach().cpu().numpy() if was_np else joints
