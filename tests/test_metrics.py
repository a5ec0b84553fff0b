"""Known-answer tests for justlmd.lmd_dataset.core.metrics (joint positions in, numbers out)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from justlmd.lmd_dataset import metrics as M
from justlmd.lmd_dataset.core.skeleton import FOOT_JOINTS, rest_joint_positions

REST = rest_joint_positions()  # T-pose, pelvis at the origin, arms horizontal
NAMES = M.GEOMETRIC_FEATURE_NAMES


def still(num_frames: int = 20, pose: np.ndarray = REST) -> np.ndarray:
    return np.repeat(pose[None], num_frames, axis=0).copy()


def random_walk_clips(seed: int, n: int = 8, num_frames: int = 60, step: float = 0.01) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [
        REST[None] + np.cumsum(rng.normal(scale=step, size=(num_frames, 24, 3)), axis=0) for _ in range(n)
    ]


def geo(joints, **kw) -> dict[str, float]:
    return dict(zip(NAMES, M.geometric_features(joints, **kw)))


# ---------------------------------------------------------------------------- FID and Div


def test_identical_sets_give_zero_fid():
    real = random_walk_clips(0)
    assert M.fid_k(real, real) == pytest.approx(0.0, abs=1e-4)
    assert M.fid_g(real, real) == pytest.approx(0.0, abs=1e-4)


def test_a_clearly_different_set_gives_a_much_larger_fid():
    real, same_kind, faster = random_walk_clips(0), random_walk_clips(1), random_walk_clips(2, step=0.03)
    assert M.fid_k(real, faster) > 50 * M.fid_k(real, same_kind) > 0
    assert M.fid_g(real, faster) > 10 * M.fid_g(real, same_kind) > 0


def test_frechet_distance_closed_form():
    # 1-D: means 0 and 3, both sample variances 2 -> 3² + 2 + 2 - 2·sqrt(2·2) = 9.
    assert M.frechet_distance([[-1.0], [1.0]], [[2.0], [4.0]]) == pytest.approx(9.0)
    # Equal covariances, shifted means: FID is the squared mean distance.
    x = np.random.default_rng(3).normal(size=(50, 4))
    assert M.frechet_distance(x, x + [1.0, 2.0, 0.0, 0.0]) == pytest.approx(5.0, abs=1e-6)


def test_normalisation_uses_the_real_sets_statistics():
    real = np.array([[0.0, 5.0], [2.0, 5.0]])  # mean (1, 5), std (1, 0)
    gen = np.array([[3.0, 6.0]])
    real_z, gen_z, mean, scale = M.normalize_features(real, gen)
    np.testing.assert_allclose(real_z, [[-1.0, 0.0], [1.0, 0.0]])
    # a dimension constant in the real set is only centred, not blown up by 1/(0 + 1e-10)
    np.testing.assert_allclose(gen_z, [[2.0, 1.0]])
    np.testing.assert_allclose(mean, [1.0, 5.0])
    np.testing.assert_allclose(scale, [1.0, 1.0])


def test_diversity_known_values():
    assert M.diversity(np.ones((4, 7))) == 0.0
    # pairwise distances 5, 10, 5
    assert M.diversity([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]]) == pytest.approx(20.0 / 3.0)
    # with the real set's statistics the rows are z-scored first: (0,0), (1,2), (2,4)
    feats = [[1.0, 0.0], [3.0, 4.0], [5.0, 8.0]]
    expected = (math.sqrt(5) + math.sqrt(20) + math.sqrt(5)) / 3
    assert M.diversity(feats, mean=[1.0, 0.0], std=[2.0, 2.0]) == pytest.approx(expected)
    with pytest.raises(ValueError, match="at least 2"):
        M.diversity([[1.0, 2.0]])


# ---------------------------------------------------------------------------- kinetic features


def test_kinetic_features_of_constant_velocity_match_the_closed_form():
    fps = 30
    v = np.array([0.3, -0.2, 0.4])  # m/s
    t = np.arange(40)[:, None, None] / fps
    joints = REST[None] + 0.7 + v * t
    k = M.kinetic_features(joints, fps=fps).reshape(24, 3)
    np.testing.assert_allclose(k[:, 0], v[0] ** 2 + v[2] ** 2, rtol=1e-9)  # horizontal: 0.25
    np.testing.assert_allclose(k[:, 1], v[1] ** 2, rtol=1e-9)  # vertical: 0.04
    np.testing.assert_allclose(k[:, 2], 0.0, atol=1e-8)  # corrected acceleration
    # the reference's 60 fps constant on the same array doubles speeds: energies x4
    k60 = M.kinetic_features(joints, fps=60).reshape(24, 3)
    np.testing.assert_allclose(k60[:, :2], 4 * k[:, :2], rtol=1e-9)
    # the faithful precedence bug gives a large spurious acceleration
    assert (M.kinetic_features(joints, fps=fps, faithful=True).reshape(24, 3)[:, 2] > 1.0).all()


def test_faithful_acceleration_of_a_still_joint_is_position_dependent():
    # p[k] - p[k-1] / dt with p constant = c gives |c| (1/dt - 1) / dt = |c| fps (fps - 1).
    fps = 30
    joints = still(25) + np.array([0.2, 0.9, -0.1])  # frame 0's pelvis is subtracted first
    rel = np.linalg.norm(REST - REST[0], axis=-1)
    k_bug = M.kinetic_features(joints, fps=fps, faithful=True).reshape(24, 3)
    np.testing.assert_allclose(k_bug[:, 2], rel * fps * (fps - 1), rtol=1e-9)
    k = M.kinetic_features(joints, fps=fps).reshape(24, 3)
    assert np.abs(k).max() == 0.0
    assert k_bug[0, 2] == 0.0  # the pelvis itself sits at the origin after the subtraction


# ---------------------------------------------------------------------------- geometric features


def test_geometric_features_are_fractions():
    for clip in random_walk_clips(4, n=3, step=0.05):
        g = M.geometric_features(clip)
        assert g.shape == (32,) and len(NAMES) == 32
        assert ((g >= 0) & (g <= 1)).all()
        assert 0 < g.sum() < 32


def test_standing_still_gives_the_expected_booleans():
    f = geo(still() + [0.0, 0.95, 0.0])
    for name in ("torso_horizontal", "r_elbow_bent", "l_elbow_bent", "r_knee_bent", "l_knee_bent"):
        assert f[name] == 0.0, name  # upright torso, straight limbs (180 degrees)
    for name in ("r_hand_fast", "l_hand_fast", "root_fast", "r_foot_raised", "l_foot_raised"):
        assert f[name] == 0.0, name
    assert f["r_arm_raised"] == f["l_arm_raised"] == 1.0  # T-pose: arms at ~90 degrees to the spine
    assert f["hands_apart"] == 1.0  # wrists ~1.44 m apart > 2.5 shoulder widths (0.98 m)


def test_lying_down_and_a_bent_elbow_flip_their_features():
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # 90 degrees about x
    assert geo(still(pose=REST @ rot_x.T))["torso_horizontal"] == 1.0
    pose = REST.copy()
    forearm = np.linalg.norm(REST[21] - REST[19])
    pose[21] = pose[19] + [0.0, forearm, 0.0]  # right forearm straight up from a horizontal upper arm
    pose[23] = pose[21] + [0.0, 0.05, 0.0]
    f = geo(still(pose=pose))
    assert f["r_elbow_bent"] == 1.0 and f["l_elbow_bent"] == 0.0


def test_velocity_features_use_the_frame_rate_unless_faithful():
    def moving(speed: float) -> np.ndarray:
        t = np.arange(30)[:, None, None] / 30.0
        return REST[None] + np.array([speed, 0.0, 0.0]) * t

    thr = 2.3 * M.HUMERUS_LENGTH  # root_fast threshold, ~0.59 m/s
    assert geo(moving(1.0))["root_fast"] == 1.0
    assert geo(moving(0.3))["root_fast"] == 0.0
    # the reference's fixed 1/120 s reads 0.3 m/s at 30 fps as 1.2 "m/s"
    assert 0.3 * 4 > thr and geo(moving(0.3), faithful=True)["root_fast"] == 1.0


# ---------------------------------------------------------------------------- BAS


def periodic_motion(shift: int = 0, period: int = 31, num_speeds: int = 155) -> np.ndarray:
    """All joints slide along x with speed 2 + cos(2π (t - shift + 1/2) / period) per frame (cm):
    speed minima at t = 15 + shift + 31 k. The period is odd and the clip holds whole periods,
    so the Gaussian's reflecting edges keep the minima where they are."""
    t = np.arange(num_speeds)
    speed = 2.0 + np.cos(2 * np.pi * (t - shift + 0.5) / period)
    x = np.concatenate([[0.0], np.cumsum(speed)]) * 0.01
    joints = still(num_speeds + 1)
    joints[..., 0] += x[:, None]
    return joints


def test_motion_beats_are_the_speed_minima():
    np.testing.assert_array_equal(M.motion_beat_frames(periodic_motion()), [15, 46, 77, 108, 139])
    np.testing.assert_array_equal(M.motion_beat_frames(periodic_motion(3)), [18, 49, 80, 111, 142])
    assert M.motion_beat_frames(still()).size == 0


@pytest.mark.parametrize("direction", ["music", "motion"])
def test_bas_is_one_on_the_beat_and_exp_of_the_shift_off_it(direction):
    music = np.array([15, 46, 77, 108, 139])
    assert M.beat_align_score(periodic_motion(), music, direction=direction) == pytest.approx(1.0)
    for d in (1, 2, 4):
        score = M.beat_align_score(periodic_motion(d), music, direction=direction)
        assert score == pytest.approx(math.exp(-(d**2) / 18.0)), d
    assert M.beat_align_score(periodic_motion(2), music, sigma=1.0, direction=direction) == pytest.approx(
        math.exp(-2.0)
    )


def test_bas_directions_differ_and_edge_cases():
    motion = periodic_motion()  # beats 15, 46, 77, 108, 139
    music = np.array([15, 200])  # 200 lies past the clip and is ignored
    assert M.beat_align_score(motion, music, direction="music") == pytest.approx(1.0)
    expected = np.mean([math.exp(-(d**2) / 18.0) for d in (0, 31, 62, 93, 124)])
    assert M.beat_align_score(motion, music, direction="motion") == pytest.approx(expected)
    assert M.beat_align_score(still(), [5, 10]) == 0.0  # no motion beat at all
    assert M.beat_align_score(motion, [155], direction="motion") > 0  # the last frame still counts
    with pytest.raises(ValueError, match="no music beats"):
        M.beat_align_score(motion, [156, 500])
    with pytest.raises(ValueError, match="direction"):
        M.beat_align_score(motion, music, direction="both")


# ---------------------------------------------------------------------------- PFC and foot sliding


def test_static_feet_give_zero_pfc():
    joints = still(60)
    bob = 0.1 * np.sin(np.arange(60) / 3.0)
    joints[:, [j for j in range(24) if j not in FOOT_JOINTS], 1] += bob[:, None]
    assert M.physical_foot_contact(joints) == 0.0


def test_pfc_closed_form_for_sliding_feet_under_a_rising_pelvis():
    num = 40
    t = np.arange(num, dtype=np.float64)
    joints = still(num)
    joints[:, 0, 1] += 0.5 * 0.002 * t**2  # constant upward acceleration: a_t / max = 1
    joints[:, list(FOOT_JOINTS), 2] += 0.01 * t[:, None]  # both feet slide 1 cm per frame
    assert M.physical_foot_contact(joints) == pytest.approx(1e4 * 0.01 * 0.01)
    # a falling pelvis: the vertical part is clamped at 0, nothing is left
    joints[:, 0, 1] = REST[0, 1] - 0.5 * 0.002 * t**2
    assert M.physical_foot_contact(joints) == 0.0


def test_foot_sliding_in_cm_per_planted_frame():
    assert M.foot_sliding(still(30)) == 0.0
    joints = still(30)
    t = np.arange(30, dtype=np.float64)
    l_ankle, r_ankle, l_toe, r_toe = FOOT_JOINTS
    joints[:, [l_ankle, l_toe], 0] += 0.006 * t[:, None]  # left foot slides 0.6 cm/frame: "in contact"
    joints[:, [r_ankle, r_toe], 2] += 0.03 * t[:, None]  # right foot moves 3 cm/frame: not in contact
    assert M.foot_sliding(joints) == pytest.approx(0.6)
    # at 60 fps the contact threshold halves (0.5 cm/frame): the slow slide no longer counts
    assert M.foot_sliding(joints, fps=60) == 0.0


# ---------------------------------------------------------------------------- the whole set


def test_evaluate_motion_set_and_table():
    real = random_walk_clips(5, n=4)
    gen = random_walk_clips(6, n=4)
    beats = [np.array([10, 30, 50])] * 4
    res = M.evaluate_motion_set(gen, real, beats)
    assert set(res) == set(M.METRIC_KEYS)
    assert all(isinstance(res[k], float) for k in M.METRIC_KEYS)
    assert res["fid_k"] > 0 and res["div_k"] > 0 and 0 <= res["bas"] <= 1
    gt = M.evaluate_motion_set(real, real, None)
    assert gt["fid_k"] == pytest.approx(0.0, abs=1e-4) and gt["bas"] is None
    # no real set: no FID or Div, but PFC; one generated clip: no Div
    solo = M.evaluate_motion_set(gen[:1], None, None)
    assert solo["fid_k"] is solo["div_g"] is None and solo["pfc"] is not None

    table = M.format_table({"model": res, "ground truth": {**gt, "gesture_accuracy": 0.75}})
    lines = table.strip().splitlines()
    assert lines[0] == "| system | FID_k | FID_g | Div_k | Div_g | BAS | PFC | Gesture acc. |"
    assert lines[2].startswith("| model |") and lines[2].endswith("| – |")
    assert "| – | " in lines[3] and "0.7500" in lines[3]


def test_bad_input_names_the_clip_and_frame():
    with pytest.raises(ValueError, match=r"generated\[1\].*\(T, 24, 3\)"):
        M.evaluate_motion_set([still(), np.zeros((10, 22, 3))], None)
    bad = still()
    bad[7, 3, 1] = np.nan
    with pytest.raises(ValueError, match="frame 7"):
        M.kinetic_features(bad)
    with pytest.raises(ValueError, match="at least 3 frames"):
        M.kinetic_features(still(2))
    with pytest.raises(ValueError, match="fps"):
        M.geometric_features(still(), fps=0)


# ---------------------------------------------------------------------------- FACT's beat detector


def _fact_reference(joints: np.ndarray, music_beats: np.ndarray, sigma: float = 3.0) -> float:
    """AIST++/FACT's ``motion_peak_onehot`` + ``alignment_score``, written out as they publish it."""
    from scipy.signal import argrelextrema

    velocity = np.zeros_like(joints, dtype=np.float32)
    velocity[1:] = joints[1:] - joints[:-1]
    envelope = np.sum(np.linalg.norm(velocity, axis=2), axis=1)
    peak_idxs = argrelextrema(envelope, np.less, axis=0, order=10)
    motion_beats = np.zeros_like(envelope, dtype=bool)
    motion_beats[peak_idxs] = 1
    if motion_beats.sum() == 0:
        return 0.0
    music_idx = np.where(music_beats)[0]
    scores = []
    for b in np.where(motion_beats)[0]:
        d = np.abs(music_idx - b).astype(np.float32)
        scores.append(np.exp(-(d[np.argmin(d)] ** 2) / 2 / sigma**2))
    return float(sum(scores) / len(scores))


def test_fact_detector_and_score_match_the_reference():
    rng = np.random.default_rng(7)
    t = np.arange(240)
    # a bouncing dance: speed dips every ~24 frames, plus jitter that σ = 5 smoothing would hide
    speed = 0.02 * (1.2 + np.cos(2 * np.pi * t / 24)) + rng.uniform(0, 0.01, t.size)
    offsets = np.cumsum(speed)[:, None] * rng.normal(size=(1, 24))
    joints = REST[None] + np.stack([offsets, 0.3 * offsets, np.zeros_like(offsets)], axis=-1)
    music_onehot = np.zeros(t.size, bool)
    music_onehot[5::24] = True
    fact_beats = M.fact_motion_beat_frames(joints)
    from scipy.signal import argrelextrema

    env = np.zeros(t.size)
    env[1:] = np.linalg.norm(np.diff(joints, axis=0), axis=-1).sum(axis=1)
    np.testing.assert_array_equal(fact_beats, argrelextrema(env, np.less, order=10)[0])
    got = M.beat_align_score(joints, np.where(music_onehot)[0], direction="motion", beat_detector="fact")
    assert got == pytest.approx(_fact_reference(joints, music_onehot), abs=1e-6)
    # the default (Bailando's smoothed detector) is a different score
    default = M.beat_align_score(joints, np.where(music_onehot)[0], direction="motion")
    assert not np.array_equal(M.motion_beat_frames(joints), fact_beats) and default != got
    with pytest.raises(ValueError, match="beat_detector must be one of"):
        M.beat_align_score(joints, [5, 29], beat_detector="edge")
    res = M.evaluate_motion_set([joints], None, [np.where(music_onehot)[0]], bas_direction="motion",
                                bas_beat_detector="fact")  # fmt: skip
    assert res["bas"] == pytest.approx(got)


def test_metric_docs_say_what_is_computed():
    def words(text: str) -> str:
        return " ".join(text.split())

    doc, bas = words(M.__doc__), words(M.beat_align_score.__doc__)
    assert "FACT/EDGE" not in doc and "FACT/EDGE" not in bas
    assert "EDGE published no BAS code" in doc and "EDGE published no BAS code" in bas
    assert "argrelextrema(order=10)" in doc and 'beat_detector="fact"' in doc
    assert "Bailando's detector with FACT's averaging" in doc
    # --faithful keeps the data's fps for the kinetic features; zero std is floored, not 1e-10
    assert "runs the kinetic features at the data's ``fps``, not at the reference's 1/60 s" in doc
    assert "6e-5" in doc and "the raw kinetic features differ" in doc
    assert "not the reference's 1/60 s" in words(M.kinetic_features.__doc__)
    assert "``std + 1e-10`` and its FID_g / Div_g explode" in doc


def test_beat_f_measure_and_phase_locking():
    from justlmd.lmd_dataset.core.metrics import beat_f_measure, phase_locking

    ref = np.arange(0.0, 10.0, 0.5)
    assert beat_f_measure(ref + 0.03, ref) == 1.0
    assert beat_f_measure(ref + 0.1, ref) == 0.0
    # one-to-one: doubling the estimates halves the precision
    assert beat_f_measure(np.sort(np.concatenate([ref, ref + 0.02])), ref) == pytest.approx(2 / 3)
    assert phase_locking(ref[1:-1] + 0.125, ref) == pytest.approx(1.0)
    assert phase_locking(np.sort(np.concatenate([ref[1:-1], ref[1:-1] + 0.25])), ref) < 1e-9
    assert np.isnan(phase_locking(ref[:2], ref))


def test_beat_lock_with_either_beat_detector():
    """Rests every 30 frames lock to a 30-frame grid with Bailando's and FACT's detectors alike,
    not to a 23-frame one; an unknown detector is a clear error."""
    from justlmd.lmd_dataset.core.metrics import MetricInputError, beat_lock, beat_lock_or_nan

    t = np.arange(600, dtype=np.float64)
    joints = np.zeros((600, 24, 3))
    joints[:, :, 0] = 0.3 * np.cos(np.pi * t / 30.0)[:, None]  # at rest on every multiple of 30
    grid, other = np.arange(0.0, 600.0, 30.0), np.arange(0.0, 600.0, 23.0)
    for detector in ("bailando", "fact"):
        assert beat_lock(joints, grid, beat_detector=detector) > 0.9
        assert beat_lock(joints, other, beat_detector=detector) < 0.5
        assert beat_lock_or_nan(joints, grid, beat_detector=detector) > 0.9
    with pytest.raises(MetricInputError, match="beat_detector"):
        beat_lock(joints, grid, beat_detector="edge")
