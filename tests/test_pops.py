"""Pops (``justlmd.lmd_dataset.core.pops``): one-frame joint jumps no dancer makes, closed over a few
frames, in the AIST++ reader, LMD-Synth 3 and the pipeline's output guard."""

from __future__ import annotations

import numpy as np
import torch

from justlmd.lmd_dataset.core.kinematics import smpl_to_joints
from justlmd.lmd_dataset.core.motion import CONTACT_SLICE, encode_motion
from justlmd.lmd_dataset.core.pops import POP_LIMIT_M, smooth_pop_features, smooth_pops


def _sway(frames: int = 60) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(frames) / 30.0
    poses = np.zeros((frames, 72))
    poses[:, 16 * 3 + 2] = -1.2 + 0.3 * np.sin(2 * np.pi * t)  # left shoulder: the arm swings
    poses[:, 17 * 3 + 2] = 1.2
    trans = np.stack([0.1 * np.sin(np.pi * t), np.full(frames, 0.9), np.zeros(frames)], axis=1)
    return poses, trans


def _max_step(poses: np.ndarray, trans: np.ndarray) -> float:
    j = smpl_to_joints(poses, trans)
    return float(np.linalg.norm(np.diff(j, axis=0), axis=-1).max())


def test_a_one_frame_arm_jump_is_spread_and_the_rest_kept():
    poses, trans = _sway()
    popped = poses.copy()
    popped[30:, 16 * 3 + 2] += 2.0  # the arm snaps 115 degrees between frames 29 and 30
    assert _max_step(popped, trans) > 0.6
    fixed_p, fixed_t, n = smooth_pops(popped, trans)
    assert n >= 1 and _max_step(fixed_p, fixed_t) <= POP_LIMIT_M
    changed = np.flatnonzero(np.abs(fixed_p - popped).max(axis=1) > 0)
    assert changed.min() >= 30 - 4 - 8 and changed.max() <= 30 + 4 + 8  # only around the jump
    same_p, same_t, none = smooth_pops(poses, trans)  # no pop: nothing changes
    assert none == 0 and np.array_equal(same_p, poses) and np.array_equal(same_t, trans)
    kept_p, _, n_kept = smooth_pops(popped, trans, frozen=np.arange(60) >= 28)
    assert n_kept == 0 and np.array_equal(kept_p, popped)  # an edit's kept frames stay


def test_feature_guard_changes_only_the_popped_frames_and_keeps_contacts():
    poses, trans = _sway()
    popped = poses.copy()
    popped[30:, 16 * 3 + 2] += 2.0
    feats = torch.as_tensor(
        np.stack([encode_motion(poses, trans), encode_motion(popped, trans)]), dtype=torch.float32
    )
    feats[..., CONTACT_SLICE] = 0.7  # the model's own contact channels
    out, n = smooth_pop_features(feats)
    assert n >= 1
    assert torch.equal(out[0], feats[0])  # the clean dance: bit for bit
    assert torch.equal(out[1, :, CONTACT_SLICE], feats[1, :, CONTACT_SLICE])
    rows = torch.nonzero((out[1] != feats[1]).any(dim=-1)).flatten()
    assert rows.min() >= 18 and rows.max() <= 42
    from justlmd.lmd_dataset.core.motion import features_to_joints

    j = features_to_joints(out[1].double())
    assert float(torch.linalg.norm(j[1:] - j[:-1], dim=-1).max()) <= POP_LIMIT_M + 0.01
