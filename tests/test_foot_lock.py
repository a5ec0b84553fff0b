"""Foot-contact clean-up (``justlmd.lmd_dataset.core.foot_lock``) and its use by ``LMDPipeline`` / the CLI.

The sliding foot is LMD-Synth's own dance (its feet are planted exactly, ``dance.planted``) with a
drift added to the pelvis, so every planted foot slides by the drift; the lock must pin it again.
The pipeline checks use the bundled ``lmd-synth-tiny`` model on a few seconds of LMD-Synth music
without lyrics (the MiniLM is not needed) and a few DDIM steps.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest
import torch

from justlmd.lmd_dataset.core.foot_lock import (
    DEFAULT_MAX_BLEND_SPEED,
    clean_contacts,
    contact_segments,
    foot_lock,
    kinematic_contacts,
    lock_features,
    lock_matrices,
    split_drifting,
    two_bone_ik,
)
from justlmd.lmd_dataset.core.kinematics import forward_kinematics
from justlmd.lmd_dataset.core.metrics import foot_sliding, physical_foot_contact
from justlmd.lmd_dataset.core.motion import decode_motion, encode_motion, features_to_joints, smpl_to_joints
from justlmd.lmd_dataset.core.rotations import axis_angle_to_matrix
from justlmd.lmd_dataset.core.skeleton import REST_OFFSETS

torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]
BUNDLED = REPO / "pipelines" / "pretrained" / "lmd-synth-tiny"
LEG_JOINTS = (1, 2, 4, 5, 7, 8)
# hip joint -> (thigh, shin) lengths in metres
BONES = {
    h: (float(np.linalg.norm(REST_OFFSETS[k])), float(np.linalg.norm(REST_OFFSETS[a])))
    for h, k, a in ((1, 4, 7), (2, 5, 8))
}


@pytest.fixture(scope="module")
def planted_song():
    """A 20 s LMD-Synth dance: (poses (T, 72) float64, trans (T, 3), planted (T, 2) bool)."""
    from justlmd.lmd_dataset.synth.generate import synthesize

    song = synthesize(1, 20)
    planted = np.asarray(song.dance.planted, dtype=bool)
    assert planted.any(axis=0).all() and (~planted).any()
    return song.motion.poses.astype(np.float64), song.motion.trans.astype(np.float64), planted


def _drift(num_frames: int, per_frame: float = 0.002) -> np.ndarray:
    """(T, 3) pelvis drift: ``per_frame`` metres per frame along x, half that along z, a wobble."""
    k = np.arange(num_frames, dtype=np.float64)
    return np.stack([per_frame * k, np.zeros_like(k), 0.5 * per_frame * k + 0.02 * np.sin(k / 15)], 1)


def _planted_slide(joints: np.ndarray, planted: np.ndarray) -> list[np.ndarray]:
    """Per foot the horizontal ankle displacement (m/frame) over frame pairs planted at both ends."""
    out = []
    for side, ankle in ((0, 7), (1, 8)):
        both = planted[:-1, side] & planted[1:, side]
        v = np.linalg.norm(np.diff(joints[:, ankle][:, [0, 2]], axis=0), axis=-1)
        out.append(v[both])
    return out


def _max_step(joints: np.ndarray) -> np.ndarray:
    """(24,) each joint's largest frame-to-frame displacement (metres)."""
    return np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=0)


# ----------------------------------------------------------------------------- contacts


def test_clean_contacts_hysteresis_gaps_and_short_runs():
    p = np.array([0, 0.7, 0.55, 0.45, 0.7, 0.3, 0, 0, 0, 0.9, 0.9, 0.9, 0, 0.9, 0, 0, 0, 0.8, 0.45, 0.2])
    # Hysteresis alone: on above 0.6, off below 0.4, else the last state.
    raw = clean_contacts(p, min_contact_frames=1, max_gap_frames=0)[:, 0]
    np.testing.assert_array_equal(
        raw.astype(int), [0, 1, 1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 0, 1, 0, 0, 0, 1, 1, 0]
    )
    # A 1-frame gap is bridged; a run of 2 frames (17, 18) is too short.
    out = clean_contacts(p, min_contact_frames=3, max_gap_frames=1)[:, 0]
    np.testing.assert_array_equal(
        out.astype(int), [0, 1, 1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0]
    )
    assert contact_segments(out) == [(1, 5), (9, 14)]
    assert contact_segments(np.zeros(5, bool)) == [] and contact_segments(np.ones(3, bool)) == [(0, 3)]
    # De-normalised model outputs overshoot [0, 1]; NaN counts as no contact.
    over = np.array([[1.07, -0.05, np.nan, 0.0, 0.0, 0.98]]).T
    np.testing.assert_array_equal(
        clean_contacts(over, min_contact_frames=1, max_gap_frames=0)[:, 0], [1, 0, 0, 0, 0, 1]
    )


def test_kinematic_contacts_plant_slow_feet_near_the_floor():
    # A still body with its ankles 8 cm and toes 2 cm above the floor: every foot joint planted.
    j = np.zeros((12, 24, 3))
    j[:, [7, 8], 1], j[:, [10, 11], 1] = 0.08, 0.02
    j[:, [7, 10], 0], j[:, [8, 11], 0] = -0.1, 0.1
    assert kinematic_contacts(j).all()
    # The left foot held still 30 cm up (a kick's apex) is not planted; the right foot sliding
    # at 2 cm per frame on the floor is not either (EDGE's 1 cm threshold).
    j[:, [7, 10], 1] += 0.3
    j[:, [8, 11], 0] += 0.02 * np.arange(12)[:, None]
    c = kinematic_contacts(j)
    assert not c.any()
    # The limits are per joint: an ankle 12 cm up is planted, a toe 12 cm up is not.
    j2 = np.zeros((5, 24, 3))
    j2[:, [7, 8, 10, 11], 1] = 0.12
    np.testing.assert_array_equal(kinematic_contacts(j2)[0], [True, True, False, False])
    # floor_height=None measures from each joint's lowest point: a body standing on a floor at
    # y = 0.5 is planted relative to it, not relative to y = 0.
    j3 = np.zeros((6, 24, 3))
    j3[:, [7, 8], 1], j3[:, [10, 11], 1] = 0.58, 0.52
    assert not kinematic_contacts(j3).any()
    assert kinematic_contacts(j3, floor_height=None).all()
    with pytest.raises(ValueError, match="joints"):
        kinematic_contacts(np.zeros((6, 22, 3)))
    with pytest.raises(ValueError, match="kinematic_ankle_height"):
        foot_lock(np.zeros((6, 72)), np.zeros((6, 3)), np.zeros((6, 4)), kinematic_ankle_height=0.0)


def test_a_two_frame_hop_is_bridged_in_model_contacts_but_not_in_kinematic_ones():
    """Standing still, then a hop of 5 cm for one frame: frames 9 and 10 move fast. Marked by the
    model, a break that short is bridged (max_gap_frames=2); found kinematically, it is not."""
    n = 24
    rot = torch.eye(3, dtype=torch.float64).expand(n, 24, 3, 3).clone()
    trans = torch.zeros(n, 3, dtype=torch.float64)
    floor = forward_kinematics(rot[:1], trans[:1])[0, [7, 8, 10, 11], 1].min()
    trans[:, 1] = 0.02 - floor  # the lowest foot joint 2 cm above the floor
    trans[10, 1] += 0.05
    kin = kinematic_contacts(forward_kinematics(rot, trans).numpy())
    assert not kin[9:11].any() and kin[:9].all() and kin[11:-1].all()
    _, by_model = lock_matrices(rot, trans, kin.astype(np.float64), kinematic_contacts=False)
    assert by_model.contact.all()
    _, by_motion = lock_matrices(rot, trans, np.zeros((n, 4)))
    np.testing.assert_array_equal(by_motion.contact[:, 0], ~np.isin(np.arange(n), [9, 10]))


def test_feet_the_model_does_not_mark_are_held_when_the_motion_plants_them(planted_song):
    """The lock's answer to a model that under-marks its contacts: with every contact channel at
    0, the dance's planted feet (slow, on the floor) are still held; the given contacts alone
    (kinematic_contacts=False) change nothing."""
    poses, trans, planted = planted_song
    drifted = trans + _drift(len(trans))  # 2 mm per frame: slow enough to count as planted
    none = np.zeros((len(poses), 4))
    off, _ = foot_lock(poses, drifted, none, kinematic_contacts=False)
    np.testing.assert_array_equal(off, poses)
    before = smpl_to_joints(poses, drifted)
    new_poses, _, info = foot_lock(poses, drifted, none, return_info=True)
    after = smpl_to_joints(new_poses, drifted)
    assert np.isfinite(new_poses).all()
    assert foot_sliding(after) < 0.3 * foot_sliding(before)
    # It holds the dance's own contacts, and no foot high in the air.
    assert info.contact[planted].mean() > 0.8
    lifted = (before[:, [7, 8], 1] > 0.16) & (before[:, [10, 11], 1] > 0.10)  # ankle and toe up
    assert lifted.sum() >= 10 and not info.contact[lifted].any()
    # The features path does the same from all-zero contact channels.
    feats = encode_motion(poses, drifted)
    feats[:, :4] = 0.0
    locked = lock_features(feats)
    assert foot_sliding(features_to_joints(locked.astype(np.float64))) < 0.3 * foot_sliding(before)
    np.testing.assert_array_equal(lock_features(feats, kinematic_contacts=False), feats)


# ----------------------------------------------------------------------------- the lock on LMD-Synth


def test_a_sliding_planted_foot_is_locked(planted_song):
    poses, trans, planted = planted_song
    drifted = trans + _drift(len(trans))
    before = smpl_to_joints(poses, drifted)
    # The given contacts only (kinematic_contacts=False): the synth's planted feet never turn.
    new_poses, new_trans, info = foot_lock(
        poses, drifted, planted.astype(np.float64), kinematic_contacts=False, return_info=True
    )
    after = smpl_to_joints(new_poses, new_trans)
    assert np.isfinite(new_poses).all()
    np.testing.assert_array_equal(new_trans, drifted)  # the pelvis is never moved
    for slid, held in zip(_planted_slide(before, planted), _planted_slide(after, planted)):
        assert slid.mean() > 0.0015  # the drift made the planted feet skate ...
        assert held.max() < 0.001  # ... and the lock holds them: < 1 mm per frame
    # Only the legs' rotations change.
    other = [j for j in range(24) if j not in LEG_JOINTS]
    p0, p1 = poses.reshape(-1, 24, 3), new_poses.reshape(-1, 24, 3)
    np.testing.assert_array_equal(p1[:, other], p0[:, other])
    np.testing.assert_allclose(
        after[:, [0, 3, 6, 9, 12, 15, 20, 21]], before[:, [0, 3, 6, 9, 12, 15, 20, 21]], atol=1e-9
    )
    # The feet stay on or above the floor where they were, and keep their orientation while held.
    assert after[:, [7, 8], 1].min() >= min(0.0, before[:, [7, 8], 1].min()) - 1e-9
    g0 = axis_angle_to_matrix(torch.as_tensor(p0))
    g1 = axis_angle_to_matrix(torch.as_tensor(p1))
    from justlmd.lmd_dataset.core.kinematics import global_rotations

    r0, r1 = global_rotations(g0).numpy(), global_rotations(g1).numpy()
    held = info.contact[:, 0]
    np.testing.assert_allclose(r1[held, 7], r0[held, 7], atol=1e-6)  # synth: planted feet do not turn


def test_split_drifting_cuts_a_creeping_foot_but_not_a_pivot():
    t = np.arange(60, dtype=np.float64)
    still = np.zeros((60, 3))
    creep = np.stack([0.01 * t, np.zeros_like(t), np.zeros_like(t)], 1)  # 1 cm per frame along x
    # Ankle and toe creep together: a new anchor every 15 frames (the first frame past 0.145 m).
    assert split_drifting([(0, 60)], creep, creep + [0.0, 0.0, 0.15], 0.145, 3) == [
        (0, 15), (15, 30), (30, 45), (45, 60)
    ]  # fmt: skip
    # A pivot keeps one end of the foot put: the toe sweeps round a still heel, or the reverse.
    ang = np.linspace(0.0, np.pi, 60)
    sweep = np.stack([0.2 * np.cos(ang), np.zeros_like(ang), 0.2 * np.sin(ang)], 1)
    assert split_drifting([(0, 60)], still, sweep, 0.15, 3) == [(0, 60)]
    assert split_drifting([(0, 60)], sweep, still, 0.15, 3) == [(0, 60)]
    # No piece shorter than min_frames is cut off at either end; other segments pass through.
    assert split_drifting([(0, 20), (30, 35)], creep, creep, 0.145, 5) == [(0, 15), (15, 20), (30, 35)]
    assert split_drifting([(0, 20)], creep, creep, 0.145, 6) == [(0, 20)]
    assert split_drifting([], creep, creep, 0.15, 3) == []


def test_a_long_contact_over_which_the_foot_creeps_is_replanted(planted_song):
    """A contact channel left on for seconds while the dance walks away (the real-dancer model did
    this for 7.5 s): held at one anchor the leg stretches after the pelvis and the foot jumps when
    it is let go; ``max_drift`` re-plants it, so it never lags far behind where the dance puts it."""
    poses, trans, _ = planted_song
    clip = slice(0, 150)
    walked = trans[clip] + _drift(150, 0.006)  # the pelvis walks 0.9 m along x over 5 s
    contacts = np.zeros((150, 2))
    contacts[:140, 0] = 1.0  # the left foot "in contact" for 140 frames, the right one never
    before = smpl_to_joints(poses[clip], walked)
    lag = {}
    for drift in (None, 0.15):
        new_poses, _ = foot_lock(poses[clip], walked, contacts, kinematic_contacts=False, max_drift=drift)
        after = smpl_to_joints(new_poses, walked)
        assert np.isfinite(after).all()
        lag[drift] = np.linalg.norm((after - before)[:, 7][:, [0, 2]], axis=-1).max()
        if drift is not None:  # no joint moves more than 2 cm farther in a frame than it did
            assert (_max_step(after) <= _max_step(before) + 0.02).all()
    assert lag[None] > 0.5  # one anchor: the held ankle ends up more than half a metre behind
    assert lag[0.15] < 0.15, lag  # re-planted: never farther behind than max_drift


def test_no_pops(planted_song):
    """Locking never makes any joint jump more between two frames than it ever did (plus 1 cm:
    a kinematic contact can end just before a foot's fastest swing, and its fade adds to it)."""
    poses, trans, planted = planted_song
    for drift in (0.001, 0.002):
        drifted = trans + _drift(len(trans), drift)
        before = smpl_to_joints(poses, drifted)
        new_poses, new_trans = foot_lock(poses, drifted, planted.astype(np.float64))
        after = smpl_to_joints(new_poses, new_trans)
        assert (_max_step(after) <= _max_step(before) + 0.01).all(), (
            _max_step(after) - _max_step(before)
        ).max()
    # Adversarial: a pelvis on a random walk and noisy 4-channel contacts (velocity labels,
    # 5 % flipped, noise added): the dance's fastest joint motion is no faster than before (+ 5 mm).
    # A knee may move a little faster than it ever did where a held foot meets a pelvis that
    # lurches toward it (two-bone geometry near full extension), never by more than 3 cm.
    rng = np.random.default_rng(0)
    jittered = trans + np.cumsum(rng.normal(0.0, 0.002, trans.shape), axis=0)
    contacts = encode_motion(poses, jittered)[:, :4].astype(np.float64)
    flips = rng.random(contacts.shape) < 0.05
    contacts[flips] = 1.0 - contacts[flips]
    before = smpl_to_joints(poses, jittered)
    new_poses, _ = foot_lock(poses, jittered, contacts + rng.normal(0.0, 0.05, contacts.shape))
    after = smpl_to_joints(new_poses, jittered)
    assert np.isfinite(after).all()
    excess = _max_step(after) - _max_step(before)
    assert excess.max() < 0.03, excess.max()
    assert _max_step(after).max() <= _max_step(before).max() + 0.005


def test_frames_far_from_contacts_are_unchanged(planted_song):
    poses, trans, planted = planted_song
    drifted = trans + _drift(len(trans))
    contacts = planted.astype(np.float64)
    contacts[:150] = 0.0
    contacts[250:] = 0.0
    new_poses, _, info = foot_lock(poses, drifted, contacts, kinematic_contacts=False, return_info=True)
    changed = info.changed.any(axis=1)
    assert changed[150:250].any()
    np.testing.assert_array_equal(new_poses[~changed], poses[~changed])  # bit for bit
    np.testing.assert_array_equal(new_poses[:100], poses[:100])
    np.testing.assert_array_equal(new_poses[300:], poses[300:])
    # The fades are smooth: the weight steps by at most 1 / blend_frames * 1.5 per frame.
    # The fades are smooth: a smoothstep over >= blend_frames + 1 frames, or a cross-fade over a
    # gap of >= max_gap_frames + 1 = 3 frames.
    assert np.abs(np.diff(info.weight, axis=0)).max() <= 1.5 / 4 + 1e-9


def test_identity_without_contacts_and_edge_cases(planted_song):
    poses, trans, _ = planted_song
    none = np.zeros((len(poses), 4))
    p1, t1 = foot_lock(poses, trans, none, kinematic_contacts=False)
    np.testing.assert_array_equal(p1, poses)
    np.testing.assert_array_equal(t1, trans)
    # One frame: too short a contact by default (identity); with min_contact_frames=1 it is
    # locked onto itself (no change beyond rounding, nothing NaN).
    p1, _ = foot_lock(poses[:1], trans[:1], np.ones((1, 4)))
    np.testing.assert_array_equal(p1, poses[:1])
    p1, _ = foot_lock(poses[:1], trans[:1], np.ones((1, 4)), min_contact_frames=1, floor_height=None)
    np.testing.assert_allclose(smpl_to_joints(p1, trans[:1]), smpl_to_joints(poses[:1], trans[:1]), atol=1e-6)
    # Every frame in contact, one anchor per foot (max_drift=None; the dance steps farther than
    # the default max_drift in these 40 frames): a drifting clip is held throughout (as far as the
    # legs reach) and stays finite.
    clip = slice(200, 240)
    drifted = trans[clip] + _drift(40, 0.001)
    p1, _ = foot_lock(poses[clip], drifted, np.ones((40, 2)), max_drift=None)
    assert np.isfinite(p1).all()
    slide = [
        np.linalg.norm(np.diff(j[:, [7, 8]][:, :, [0, 2]], axis=0), axis=-1)
        for j in (smpl_to_joints(poses[clip], drifted), smpl_to_joints(p1, drifted))
    ]
    assert slide[1].mean() < 0.2 * slide[0].mean()


def test_unreachable_targets_stay_finite_and_clamped(planted_song):
    poses, trans, _ = planted_song
    n = 60
    p, t = poses[:n].copy(), trans[:n].copy()
    # Both feet claim contact for 45 frames, and over the last 15 the pelvis shoots up 0.6 m and
    # 0.3 m sideways: the anchors (mostly from the first 30 frames) go far out of reach. The
    # legs extend towards them (never past full length) and nothing is NaN. One anchor per contact
    # (max_drift=None): the feet follow the pelvis, and would otherwise be re-planted in reach.
    k = np.arange(n)
    rise = np.clip((k - 30) / 10, 0, 1)
    t[:, 1] += 0.6 * rise
    t[:, 0] += 0.3 * rise
    contacts = np.zeros((n, 4))
    contacts[:45] = 1.0
    new_poses, _, info = foot_lock(p, t, contacts, max_drift=None, return_info=True)
    assert np.isfinite(new_poses).all()
    j = smpl_to_joints(new_poses, t)
    for hip, ankle, side in ((1, 7, 0), (2, 8, 1)):
        reach = np.linalg.norm(j[:, ankle] - j[:, hip], axis=-1)
        length = sum(BONES[hip])
        assert reach.max() < length
        far = np.linalg.norm(info.target[:, side] - j[:, hip], axis=-1) > length
        assert far.sum() >= 5 and (reach[far] > 0.95 * length).all()  # stretched toward it
    # Degenerate IK inputs: a target on the hip, a straight leg, a target behind: all finite.
    hip = torch.zeros(4, 3, dtype=torch.float64)
    knee = torch.tensor([[0, -0.39, 0.0], [0, -0.39, 0], [0, -0.3, 0.2], [0, -0.39, 0]], dtype=torch.float64)
    ankle = knee + torch.tensor([[0, -0.43, 0.0]], dtype=torch.float64)
    target = torch.tensor([[0, 0, 0.0], [0, -2.0, 0], [0, 0.8, 0], [0, -0.6, -0.2]], dtype=torch.float64)
    axis = torch.tensor([[1.0, 0, 0]], dtype=torch.float64).expand(4, 3)
    r_thigh, r_shin = two_bone_ik(hip, knee, ankle, target, axis, 0.39, 0.43)
    assert torch.isfinite(r_thigh).all() and torch.isfinite(r_shin).all()
    eye = torch.eye(3, dtype=torch.float64)
    for r in (r_thigh, r_shin):  # proper rotations
        torch.testing.assert_close(r @ r.transpose(-1, -2), eye.expand(4, 3, 3), atol=1e-9, rtol=0)


def test_ik_reaches_reachable_targets_and_keeps_the_knee_plane(planted_song):
    from justlmd.lmd_dataset.core.kinematics import global_rotations

    poses, trans, planted = planted_song
    rot = axis_angle_to_matrix(torch.as_tensor(poses).reshape(-1, 24, 3))
    tr = torch.as_tensor(trans)
    j0 = forward_kinematics(rot, tr)
    glob = global_rotations(rot)
    rng = np.random.default_rng(1)
    for hip, knee, ankle in ((1, 4, 7), (2, 5, 8)):
        # Every frame of the dance, the ankle target 3 cm away in a random direction.
        step = rng.normal(size=(len(poses), 3))
        target = j0[:, ankle] + torch.as_tensor(0.03 * step / np.linalg.norm(step, axis=-1, keepdims=True))
        r_thigh, r_shin = two_bone_ik(
            j0[:, hip], j0[:, knee], j0[:, ankle], target, glob[:, knee][:, :, 0], *BONES[hip]
        )
        g_hip, g_knee = r_thigh @ glob[:, hip], r_shin @ glob[:, knee]
        knee_new = j0[:, hip] + g_hip @ torch.as_tensor(REST_OFFSETS[knee])
        ankle_new = knee_new + g_knee @ torch.as_tensor(REST_OFFSETS[ankle])
        reach = (target - j0[:, hip]).norm(dim=-1).numpy()
        current = (j0[:, ankle] - j0[:, hip]).norm(dim=-1).numpy()
        ok = reach < np.maximum(0.95 * sum(BONES[hip]), current)  # below the soft reach: exact
        assert ok.mean() > 0.5
        np.testing.assert_allclose(ankle_new[ok].numpy(), target[ok].numpy(), atol=1e-9)
        # The knee bends the same way as before: the leg's plane turns by the swing only.
        n0 = torch.cross(j0[:, ankle] - j0[:, hip], j0[:, knee] - j0[:, hip], dim=-1)
        n1 = torch.cross(ankle_new - j0[:, hip], knee_new - j0[:, hip], dim=-1)
        cos = ((n0 * n1).sum(-1) / n0.norm(dim=-1) / n1.norm(dim=-1)).numpy()
        bent = (n0.norm(dim=-1) / (j0[:, ankle] - j0[:, hip]).norm(dim=-1)).numpy() > 0.03
        assert bent.mean() > 0.5 and cos[bent].min() > 0.99
    # Through lock_matrices the foot keeps its global orientation (lock_heading=False).
    n = 150
    new, info = lock_matrices(rot[:n], tr[:n] + torch.as_tensor(_drift(n)), planted[:n], lock_heading=False)
    assert info.changed.any()
    np.testing.assert_allclose(
        global_rotations(new)[:, [7, 8, 10, 11]].numpy(), glob[:n, [7, 8, 10, 11]].numpy(), atol=1e-9
    )


def test_batched_torch_and_feature_inputs(planted_song):
    poses, trans, planted = planted_song
    n = 120
    drifted = trans[:n] + _drift(n)
    contacts = planted[:n].astype(np.float64)
    ref, _ = foot_lock(poses[:n], drifted, contacts)
    # torch in, torch out; batched (2, T, ...) equals two single calls.
    pt, tt = foot_lock(torch.as_tensor(poses[:n]), torch.as_tensor(drifted), torch.as_tensor(contacts))
    assert isinstance(pt, torch.Tensor) and pt.dtype == torch.float64
    np.testing.assert_array_equal(pt.numpy(), ref)
    pb, _ = foot_lock(
        np.stack([poses[:n], poses[:n]]),
        np.stack([drifted, drifted]),
        np.stack([contacts, 0 * contacts]),
        kinematic_contacts=False,
    )
    np.testing.assert_array_equal(pb[0], foot_lock(poses[:n], drifted, contacts, kinematic_contacts=False)[0])
    np.testing.assert_array_equal(pb[1], poses[:n])
    # Features: the same lock driven by the feature's own contact channels (4 of them here).
    feats = encode_motion(poses[:n], drifted)
    feats[:, :4] = np.repeat(contacts, 2, axis=1)[:, [0, 2, 1, 3]]
    locked, info = lock_features(feats, return_info=True)
    assert locked.dtype == np.float32 and locked.shape == feats.shape
    np.testing.assert_array_equal(locked[:, :7], feats[:, :7])  # contacts and root as given
    rows = info.changed.any(axis=1)
    np.testing.assert_array_equal(locked[~rows], feats[~rows])
    by_poses, _ = foot_lock(*decode_motion(feats.astype(np.float64)), feats[:, :4].astype(np.float64))
    np.testing.assert_allclose(
        features_to_joints(locked.astype(np.float64)), smpl_to_joints(by_poses, drifted), atol=2e-5
    )
    with pytest.raises(ValueError, match="contacts"):
        foot_lock(poses[:n], drifted, np.ones((n, 3)))
    with pytest.raises(ValueError, match="trans"):
        foot_lock(poses[:n], drifted[:-1], contacts)


def test_fast_enough(planted_song):
    import time

    poses, trans, planted = planted_song
    reps = int(np.ceil(900 / len(poses)))  # a 30 s dance
    p, t = np.tile(poses, (reps, 1))[:900], np.tile(trans, (reps, 1))[:900] + _drift(900)
    c = np.tile(planted, (reps, 1))[:900].astype(np.float64)
    foot_lock(p, t, c)
    t0 = time.perf_counter()
    foot_lock(p, t, c)
    assert time.perf_counter() - t0 < 0.5


# ----------------------------------------------------------------------------- pipeline and CLI


@pytest.fixture(scope="module")
def bundled():
    if not (BUNDLED / "model_index.json").is_file():
        pytest.skip("the bundled model is not present")
    from justlmd.pipelines import load_pipeline

    pipe = load_pipeline(BUNDLED)
    pipe.set_progress_bar_config(disable=True)
    return pipe


@pytest.fixture(scope="module")
def synth_audio(tmp_path_factory):
    """(path of a 12 s LMD-Synth song, its dance's first frame in seconds)."""
    from justlmd.lmd_dataset.synth import music
    from justlmd.lmd_dataset.synth.generate import synthesize

    song = synthesize(7, 12)
    path = tmp_path_factory.mktemp("foot_lock") / "song.wav"
    music.render_song(song.plan, path)
    return path, float(song.dance.t0)


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_pipeline_foot_lock_false_is_the_raw_output(bundled, synth_audio):
    path, t0 = synth_audio
    # beat snapping off: this is about the lock (tests/test_pipeline.py checks that the two compose)
    kw = dict(start=t0, duration=4.0, num_inference_steps=4, beat_snap=False)
    raw = bundled(str(path), None, generator=_gen(), output_type="features", **kw).features
    # "features" is the raw model output whatever foot_lock says.
    locked_feats = bundled(str(path), None, generator=_gen(), output_type="features", foot_lock=True, **kw)
    np.testing.assert_array_equal(locked_feats.features, raw)
    off = bundled(str(path), None, generator=_gen(), foot_lock=False, **kw)
    # Exactly what the pipeline gave before the lock existed: the raw features, decoded.
    f = torch.as_tensor(raw).double()
    poses, trans = decode_motion(f)
    np.testing.assert_array_equal(off.features, raw)
    np.testing.assert_array_equal(off.poses, poses.float().numpy())
    np.testing.assert_array_equal(off.trans, trans.float().numpy())
    np.testing.assert_array_equal(off.joints, features_to_joints(f).float().numpy())
    on = bundled(str(path), None, generator=_gen(), **kw)  # the default is on
    np.testing.assert_array_equal(on.features, lock_features(raw))
    np.testing.assert_array_equal(on.trans, off.trans)
    assert not np.array_equal(on.poses, off.poses)
    joints = bundled(str(path), None, generator=_gen(), output_type="joints", **kw).joints
    np.testing.assert_array_equal(joints, on.joints)
    # A FootLockConfig locks with its settings: exactly lock_features with that config.
    from justlmd.lmd_dataset.core.foot_lock import FootLockConfig

    cfg = FootLockConfig(max_drift=None, blend_frames=8)
    tuned = bundled(str(path), None, generator=_gen(), foot_lock=cfg, **kw)
    np.testing.assert_array_equal(tuned.features, lock_features(raw, cfg))
    assert not np.array_equal(tuned.features, on.features)
    np.testing.assert_array_equal(
        bundled(str(path), None, generator=_gen(), foot_lock=FootLockConfig(), **kw).features, on.features
    )
    with pytest.raises(ValueError, match="foot_lock must be True, False or a FootLockConfig, got 'yes'"):
        bundled(str(path), None, generator=_gen(), foot_lock="yes", **kw)


def test_pipeline_foot_lock_reduces_foot_sliding(bundled, synth_audio):
    path, t0 = synth_audio
    kw = dict(start=t0, duration=8.0, num_inference_steps=10, output_type="joints")
    off = bundled(str(path), None, generator=_gen(1), foot_lock=False, **kw).joints[0]
    on = bundled(str(path), None, generator=_gen(1), **kw).joints[0]
    assert np.isfinite(on).all()
    # The bundled model skates (~0.3 cm per planted frame); locked, ~0.05 (bench_foot_lock.py).
    assert foot_sliding(on) < 0.7 * foot_sliding(off)
    assert physical_foot_contact(on) <= physical_foot_contact(off)
    # No pops: the fastest joint motion is no faster, and no joint faster by more than what a
    # fade may add to a foot (max_blend_speed, 3 cm per frame), than it was.
    assert _max_step(on).max() <= _max_step(off).max() + 0.005
    assert (_max_step(on) <= _max_step(off) + DEFAULT_MAX_BLEND_SPEED).all()


def test_cli_no_foot_lock_flag(monkeypatch, tmp_path, bundled, synth_audio):
    import sys

    from justlmd.cli import main
    from justlmd.pipelines import generate_cli

    parser = argparse.ArgumentParser()
    generate_cli.add_arguments(parser)
    assert parser.parse_args(["song.wav", "--out", "x.npz"]).foot_lock is True
    assert parser.parse_args(["song.wav", "--out", "x.npz", "--no-foot-lock"]).foot_lock is False
    path, t0 = synth_audio
    kw = dict(start=round(t0, 2), duration=2.0, num_inference_steps=2, generator=_gen(3))
    for flag, lock in (([], True), (["--no-foot-lock"], False)):
        out = tmp_path / f"dance_{lock}.npz"
        argv = ["generate", str(path), "--out", str(out), "--model", str(BUNDLED), "--steps", "2"]
        argv += ["--start", str(kw["start"]), "--duration", "2", "--seed", "3", *flag]
        monkeypatch.setattr(sys, "argv", ["justlmd", *argv])
        assert main(argv) == 0
        ref = bundled(str(path), None, foot_lock=lock, **{**kw, "generator": _gen(3)})
        with np.load(out, allow_pickle=False) as data:
            np.testing.assert_array_equal(data["smpl_poses"], ref.poses[0])


def test_one_frozen_config_drives_every_entry_point():
    import dataclasses

    from justlmd.lmd_dataset.core.foot_lock import FootLockConfig, foot_lock, lock_features

    rng = np.random.default_rng(0)
    feats = rng.normal(0, 0.3, (60, 151)).astype(np.float32)
    feats[:, :4] = (np.arange(60) % 20 < 12)[:, None]  # both feet planted for 12 of every 20 frames
    cfg = FootLockConfig(blend_frames=8, lock_heading=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.blend_frames = 3  # type: ignore[misc]
    # A config and the same settings as keywords give the same motion; keywords override it.
    np.testing.assert_array_equal(
        lock_features(feats, cfg), lock_features(feats, blend_frames=8, lock_heading=False)
    )
    np.testing.assert_array_equal(
        lock_features(feats, FootLockConfig(), blend_frames=8, lock_heading=False), lock_features(feats, cfg)
    )
    assert not np.array_equal(lock_features(feats, cfg), lock_features(feats))
    # Bad settings are refused once, up front, naming what was expected.
    with pytest.raises(
        TypeError, match=r"unknown foot-lock option\(s\) \['blend'\]; expected some of .*blend_frames"
    ):
        lock_features(feats, blend=3)
    with pytest.raises(ValueError, match="max_blend_speed must be positive"):
        FootLockConfig(max_blend_speed=0.0)
    with pytest.raises(ValueError, match=r"max_drift must be positive \(metres\) or None, got -0.1"):
        FootLockConfig(max_drift=-0.1)
    poses, trans = np.zeros((60, 72)), np.zeros((60, 3))
    with pytest.raises(ValueError, match="min_contact_frames >= 1"):
        foot_lock(poses, trans, feats[:, :4], min_contact_frames=0)
