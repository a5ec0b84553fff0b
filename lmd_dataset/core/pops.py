"""Pops: one-frame jumps of a joint that no dancer makes, found and spread over a few frames.

Shared by the AIST++ reader (its glitch repair), LMD-Synth 3's choreographer and the pipeline's
output guard, so the three agree on what a pop is and how it is closed. A pop is a joint moving
more than :data:`POP_LIMIT_M` metres in one frame at 30 fps (13.5 m/s; the 99.9th percentile of
real dancers' hands in ``../shared/aistpp`` is 0.46 m, of the held-out dancers 0.34 m). It is closed
by replacing :data:`POP_HALF_FRAMES` frames either side of it with a slerp (joint rotations) and
lerp (root position) between the frames that bound them.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = [
    "POP_HALF_FRAMES",
    "POP_LIMIT_M",
    "interpolate_frames",
    "rotvec_quats",
    "smooth_pop_features",
    "smooth_pops",
]

POP_LIMIT_M = 0.45  # a joint moving more than this in one frame (metres at 30 fps) ...
POP_HALF_FRAMES = 4  # ... is spread over this many frames either side


def rotvec_quats(poses: np.ndarray) -> np.ndarray:
    """Axis-angle poses ``(T, 3J)`` -> unit quaternions ``(T, J, 4)`` (x, y, z, w)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(poses.reshape(-1, 3)).as_quat().reshape(poses.shape[0], -1, 4)


def interpolate_frames(poses: np.ndarray, trans: np.ndarray, a: int, b: int) -> None:
    """Replace frames ``a+1 .. b-1`` of ``poses (T, 72)`` / ``trans (T, 3)`` in place by slerp /
    lerp between the frames ``a`` and ``b``."""
    from scipy.spatial.transform import Rotation

    n = b - a
    w = np.arange(1, n) / n
    qa, qb = rotvec_quats(poses[a : a + 1])[0], rotvec_quats(poses[b : b + 1])[0]
    flip = (qa * qb).sum(-1) < 0
    qb = np.where(flip[:, None], -qb, qb)
    omega = np.arccos(np.clip((qa * qb).sum(-1), -1.0, 1.0))  # (24,)
    so = np.sin(omega)
    near = so < 1e-6
    w0 = np.where(
        near[None], 1 - w[:, None], np.sin((1 - w[:, None]) * omega[None]) / np.where(near, 1, so)[None]
    )
    w1 = np.where(near[None], w[:, None], np.sin(w[:, None] * omega[None]) / np.where(near, 1, so)[None])
    q = w0[..., None] * qa[None] + w1[..., None] * qb[None]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    poses[a + 1 : b] = Rotation.from_quat(q.reshape(-1, 4)).as_rotvec().reshape(n - 1, 72)
    trans[a + 1 : b] = trans[a][None] + w[:, None] * (trans[b] - trans[a])[None]


def smooth_pops(
    poses: np.ndarray,
    trans: np.ndarray,
    limit_m: float = POP_LIMIT_M,
    half_frames: int = POP_HALF_FRAMES,
    frozen: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Spread every one-frame joint jump above ``limit_m`` over ``2 * half_frames + 1`` frames.

    Args:
        poses: ``(T, 72)`` SMPL axis-angle; trans: ``(T, 3)`` metres.
        limit_m: the largest joint step (metres per frame) left alone.
        half_frames: frames replaced on each side of a jump.
        frozen: ``(T,)`` bool, frames that must not change (an edit's kept frames): a jump whose
            window would touch one is left alone.

    Returns:
        ``(poses, trans, fixed)``: copies with the jumps closed (up to three passes, since closing
        one can leave a smaller one at the window's edge) and how many windows were interpolated.
    """
    from .kinematics import smpl_to_joints

    poses, trans = poses.copy(), trans.copy()
    n, fixed = len(poses), 0
    for _ in range(3):
        j = smpl_to_joints(poses, trans)
        bad = np.flatnonzero(np.linalg.norm(np.diff(j, axis=0), axis=-1).max(axis=1) > limit_m)
        if bad.size == 0:
            break
        for f in bad:
            a, b = max(0, int(f) - half_frames), min(n - 1, int(f) + 1 + half_frames)
            if b - a < 2 or (frozen is not None and frozen[a + 1 : b].any()):
                continue
            interpolate_frames(poses, trans, a, b)
            fixed += 1
    return poses, trans, fixed


def smooth_pop_features(
    features: torch.Tensor, frozen: torch.Tensor | None = None, limit_m: float = POP_LIMIT_M
) -> tuple[torch.Tensor, int]:
    """:func:`smooth_pops` on 151-d features ``(B, T, 151)`` (the pipeline's output guard).

    Only the frames of a closed jump change (their rotation and root channels, re-encoded; the
    contact channels stay the model's); a dance without pops comes back bit for bit. ``frozen``:
    bool frames that must not change, ``(T,)``, ``(B, T)`` or a per-channel ``(B or 1, T, 151)``
    mask (a frame with any kept channel is frozen). Returns ``(features, windows fixed)``.
    """
    from .motion import CONTACT_SLICE, decode_motion, encode_motion

    out, total = features, 0
    for i in range(features.shape[0]):
        raw = features[i].detach().cpu().double().numpy()
        poses, trans = decode_motion(raw)
        mask = None
        if frozen is not None:
            fz = frozen if frozen.ndim == 1 else frozen[i if frozen.shape[0] > 1 else 0]  # broadcast
            mask = fz.detach().cpu().numpy().astype(bool)
            if mask.ndim > 1:  # a per-channel mask: a frame is frozen if any of its channels is
                mask = mask.any(axis=-1)
        new_p, new_t, fixed = smooth_pops(np.asarray(poses), np.asarray(trans), limit_m, frozen=mask)
        if not fixed:
            continue
        total += fixed
        changed = np.flatnonzero(
            (np.abs(new_p - poses).max(axis=1) > 0) | (np.abs(new_t - trans).max(axis=1) > 0)
        )
        enc = torch.as_tensor(encode_motion(new_p, new_t), dtype=features.dtype, device=features.device)
        if out is features:
            out = features.clone()
        rows = torch.as_tensor(changed, device=features.device)
        body = [c for c in range(features.shape[-1]) if not (CONTACT_SLICE.start <= c < CONTACT_SLICE.stop)]
        cols = torch.as_tensor(body, device=features.device)
        out[i, rows[:, None], cols[None, :]] = enc[rows[:, None], cols[None, :]]
    return out, total
