"""The SMPL motion representation: rotations, FK, 151-d features, contacts, normaliser, and the
EasyMocap camera -> world conversion on the real sample."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from justlmd.lmd_dataset import rotations as R
from justlmd.lmd_dataset.core.easymocap import (
    canonicalize,
    load_smplfull,
    motion_to_smplfull,
    parse_smplfull,
    write_smplfull,
)
from justlmd.lmd_dataset.core.kinematics import forward_kinematics
from justlmd.lmd_dataset.core.motion import (
    MOTION_DIM,
    Motion,
    decode_motion,
    encode_motion,
    features_to_joints,
    foot_contacts,
    smpl_to_joints,
    smplfit_to_motion,
)
from justlmd.lmd_dataset.core.skeleton import PARENTS, REST_OFFSETS, rest_joint_positions
from justlmd.lmd_dataset.normalizer import MotionNormalizer


def _random_axis_angles(n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    axis = torch.randn(n, 3, generator=g, dtype=torch.float64)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    angle = torch.rand(n, 1, generator=g, dtype=torch.float64) * math.pi
    # Include angles right at 0 and pi, and just around them.
    special = torch.tensor(
        [0.0, 1e-9, 1e-6, 1e-3, math.pi - 1e-3, math.pi - 1e-6, math.pi], dtype=torch.float64
    )
    angle[: len(special), 0] = special
    return axis * angle


def _rot_dist(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Geodesic angle between two sets of rotation matrices."""
    rel = a.transpose(-1, -2) @ b
    cos = ((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)
    return torch.acos(cos)


def test_axis_angle_6d_round_trip_including_0_and_pi():
    aa = _random_axis_angles(2000)
    m = R.axis_angle_to_matrix(aa)
    back = R.rot6d_to_axis_angle(R.axis_angle_to_rot6d(aa))
    assert _rot_dist(R.axis_angle_to_matrix(back), m).max() < 1e-5
    # as rotations: matrices agree elementwise too
    assert (R.axis_angle_to_matrix(back) - m).abs().max() < 1e-5


def test_quaternion_paths_agree():
    aa = _random_axis_angles(1000, seed=1)
    m = R.axis_angle_to_matrix(aa)
    q1 = R.axis_angle_to_quaternion(aa)
    q2 = R.matrix_to_quaternion(m)
    # q and -q are the same rotation
    diff = torch.minimum((q1 - q2).abs().amax(-1), (q1 + q2).abs().amax(-1))
    assert diff.max() < 1e-6
    assert (R.quaternion_to_matrix(q1) - m).abs().max() < 1e-9
    assert _rot_dist(R.axis_angle_to_matrix(R.quaternion_to_axis_angle(q1)), m).max() < 1e-6


def test_matrices_are_rotations_and_euler_round_trips():
    aa = _random_axis_angles(500, seed=2)
    m = R.axis_angle_to_matrix(aa)
    eye = torch.eye(3, dtype=m.dtype)
    assert (m @ m.transpose(-1, -2) - eye).abs().max() < 1e-12
    assert (torch.linalg.det(m) - 1).abs().max() < 1e-12
    for order in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"):
        e = R.matrix_to_euler(m, order)
        assert (R.euler_to_matrix(e, order) - m).abs().max() < 1e-6, order


def test_gradients_are_finite_at_zero_and_pi():
    aa = torch.tensor([[0.0, 0.0, 0.0], [1e-8, 0.0, 0.0], [math.pi, 0.0, 0.0], [0.0, 0.0, math.pi - 1e-7]],
                      dtype=torch.float64, requires_grad=True)  # fmt: skip
    m = R.axis_angle_to_matrix(aa)
    out = R.matrix_to_axis_angle(R.rot6d_to_matrix(R.matrix_to_rot6d(m)))
    (out.sum() + m.sum()).backward()
    assert torch.isfinite(aa.grad).all()
    d6 = torch.randn(10, 6, requires_grad=True)
    R.rot6d_to_matrix(d6).sum().backward()
    assert torch.isfinite(d6.grad).all()


def test_fk_zero_pose_is_cumulative_rest_offsets_and_translation_equivariant():
    zero = torch.zeros(5, 24, 3, dtype=torch.float64)
    root = torch.zeros(5, 3, dtype=torch.float64)
    joints = forward_kinematics(zero, root)
    expected = torch.as_tensor(rest_joint_positions())
    assert (joints - expected).abs().max() < 1e-12
    # cumulative offsets by hand for one chain: pelvis -> l_hip -> l_knee -> l_ankle
    chain = REST_OFFSETS[1] + REST_OFFSETS[4] + REST_OFFSETS[7]
    assert np.allclose(joints[0, 7].numpy(), chain)
    aa = _random_axis_angles(24 * 5, seed=3).reshape(5, 24, 3)
    shift = torch.tensor([0.3, -1.2, 2.5], dtype=torch.float64)
    a = forward_kinematics(aa, root)
    b = forward_kinematics(aa, root + shift)
    assert ((b - a) - shift).abs().max() < 1e-12
    # matrices give the same as axis-angle
    assert (forward_kinematics(R.axis_angle_to_matrix(aa), root) - a).abs().max() < 1e-12
    # bone lengths are preserved by any pose
    for j in range(1, 24):
        length = (a[:, j] - a[:, PARENTS[j]]).norm(dim=-1)
        assert torch.allclose(length, torch.as_tensor(np.linalg.norm(REST_OFFSETS[j])).expand(5))


def _dance_like(T: int = 200, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    poses = np.zeros((T, 72))
    for j in range(24):
        for k in range(3):
            poses[:, 3 * j + k] = (
                0.4 * rng.standard_normal() * np.sin(2 * np.pi * rng.uniform(0.2, 2) * t + rng.uniform(0, 6))
            )
    poses[:, :3] += np.array([0.0, 1.0, 0.0]) * t[:, None]  # turning
    trans = np.stack([0.3 * np.sin(t), 0.9 + 0.05 * np.sin(4 * t), 0.2 * t], 1)
    return poses, trans


def test_encode_decode_reproduces_joints():
    poses, trans = _dance_like()
    feats = encode_motion(poses, trans)
    assert feats.shape == (200, MOTION_DIM) and feats.dtype == np.float32
    p2, t2 = decode_motion(feats)
    j1 = smpl_to_joints(poses, trans)
    assert np.abs(smpl_to_joints(p2.astype(np.float64), t2.astype(np.float64)) - j1).max() < 1e-4
    assert np.abs(features_to_joints(feats) - j1).max() < 1e-4
    # torch in -> torch out, batched, differentiable
    ft = torch.as_tensor(feats)[None].repeat(2, 1, 1).requires_grad_(True)
    jt = features_to_joints(ft)
    assert isinstance(jt, torch.Tensor) and jt.shape == (2, 200, 24, 3)
    jt.sum().backward()
    assert torch.isfinite(ft.grad).all()


def test_contacts_one_planted_one_swinging_foot():
    # Left leg planted the whole time; the right leg alternates 0.5 s swings at constant angular
    # speed (forward, then back) with 0.5 s holds, so the truth is known frame by frame.
    T = 120
    angle = np.zeros(T)
    moving = np.zeros(T, bool)
    a = 0.0
    for f in range(T):
        phase = (f // 15) % 4  # swing fwd, hold, swing back, hold
        if phase in (0, 2):
            a += (0.6 / 15) * (1 if phase == 0 else -1)
            moving[f] = True
        angle[f] = a
    poses = np.zeros((T, 72))
    poses[:, 3 * 2] = angle  # r_hip about x
    trans = np.tile([0.0, 0.95, 0.0], (T, 1))
    c = foot_contacts(smpl_to_joints(poses, trans))
    # the contact at frame f looks at the motion from f to f + 1
    truth_moving = np.append(moving[1:], moving[-1])
    assert (c[:, 0] == 1).mean() >= 0.95 and (c[:, 2] == 1).mean() >= 0.95  # planted left ankle/toe
    assert ((c[:, 1] == 0) == truth_moving).mean() >= 0.95
    assert ((c[:, 3] == 0) == truth_moving).mean() >= 0.95


def test_normalizer_fit_save_load(tmp_path):
    poses, trans = _dance_like()
    feats = torch.as_tensor(encode_motion(poses, trans))
    norm = MotionNormalizer().fit(feats)
    x = norm.normalize(feats)
    assert x.min() >= -1 - 1e-5 and x.max() <= 1 + 1e-5
    assert (norm.denormalize(x) - feats).abs().max() < 1e-5
    norm.save_pretrained(tmp_path / "norm")
    assert not list((tmp_path / "norm").glob("*.bin")) and list((tmp_path / "norm").glob("*.safetensors"))
    loaded = MotionNormalizer.from_pretrained(tmp_path / "norm")
    assert torch.equal(loaded.data_min, norm.data_min) and torch.equal(loaded.data_max, norm.data_max)


def test_normalizer_fit_in_blocks_matches_the_whole_array_and_checks_every_block(monkeypatch):
    import justlmd.lmd_dataset.normalizer as normalizer_module

    rng = np.random.default_rng(0)
    feats = rng.normal(size=(40, 30, 151)).astype(np.float32) * rng.uniform(0.1, 5.0, 151).astype(np.float32)
    whole = MotionNormalizer().fit(feats)
    monkeypatch.setattr(normalizer_module, "_FIT_BLOCK_ROWS", 7)  # 1 200 rows in 172 blocks
    blocks = MotionNormalizer().fit(feats)
    flat = feats.reshape(-1, 151)
    assert torch.equal(blocks.data_min, whole.data_min) and torch.equal(blocks.data_max, whole.data_max)
    np.testing.assert_array_equal(blocks.data_min.numpy(), flat.min(0))
    np.testing.assert_array_equal(blocks.data_max.numpy(), flat.max(0))
    bad = feats.copy()
    bad[-1, -1, 3] = np.inf  # in the last block only
    with pytest.raises(ValueError, match="non-finite"):
        MotionNormalizer().fit(bad)
    with pytest.raises(ValueError, match="empty"):
        MotionNormalizer().fit(np.zeros((0, 151), np.float32))
    # integer features (a hand-made set) are fitted too
    ints = MotionNormalizer().fit(np.arange(2 * 151).reshape(2, 151))
    assert ints.data_min[0] == 0 and ints.data_max[-1] == 2 * 151 - 1


def test_bad_input_names_the_field_or_frame():
    poses, trans = _dance_like(10)
    with pytest.raises(ValueError, match="poses"):
        Motion(poses[:, :70], trans)
    with pytest.raises(ValueError, match="trans"):
        Motion(poses, trans[:, :2])
    bad = poses.copy()
    bad[7, 5] = np.nan
    with pytest.raises(ValueError, match="frame 7"):
        Motion(bad, trans)
    with pytest.raises(ValueError, match="151"):
        decode_motion(np.zeros((10, 150)))
    m = Motion(poses, trans)
    data = motion_to_smplfull(m)
    del data["000004"]
    with pytest.raises(ValueError, match="000004"):
        parse_smplfull(data, source="song/smplfull.json")
    data = motion_to_smplfull(m)
    data["000003"]["annots"][0]["Th"] = [[float("nan"), 0, 0]]
    with pytest.raises(ValueError, match=r"000003.*Th"):
        parse_smplfull(data)


def test_npz_round_trip_is_aistpp_convention(tmp_path):
    poses, trans = _dance_like(50)
    m = Motion(poses, trans, betas=np.arange(10))
    path = m.save_npz(tmp_path / "dance.npz")
    with np.load(path) as d:
        assert d["smpl_poses"].shape == (50, 72) and d["smpl_trans"].shape == (50, 3)
    back = Motion.load(path)
    assert np.allclose(back.poses, m.poses) and np.allclose(back.trans, m.trans) and back.fps == 30


def _synthetic_grounded_motion(T: int = 300) -> Motion:
    """Stepping in place with feet on a level floor, already canonical."""
    t = np.arange(T) / 30.0
    poses = np.zeros((T, 72))
    poses[:, 3 * 1] = 0.3 * np.clip(np.sin(2 * np.pi * t), 0, None)  # l_hip
    poses[:, 3 * 4] = -0.6 * np.clip(np.sin(2 * np.pi * t), 0, None)  # l_knee
    poses[:, 3 * 2] = 0.3 * np.clip(-np.sin(2 * np.pi * t), 0, None)
    poses[:, 3 * 5] = -0.6 * np.clip(-np.sin(2 * np.pi * t), 0, None)
    poses[:, 1] = 0.3 * t  # slow turn about y
    trans = np.stack([0.8 * np.sin(0.5 * t), np.full(T, 0.95), 0.8 * np.cos(0.5 * t)], 1)
    p, tr, _ = canonicalize(poses, trans)
    return Motion(p, tr)


def test_canonicalize_is_idempotent_and_camera_round_trip_is_exact(tmp_path):
    m = _synthetic_grounded_motion()
    p2, t2, info = canonicalize(m.poses, m.trans)
    assert info["tilt_deg"] < 1e-4
    assert np.abs(smpl_to_joints(p2, t2) - m.joints()).max() < 1e-5
    for tilt in (0.0, 4.0):
        path = write_smplfull(tmp_path / f"smplfull_{tilt}.json", m, tilt_deg=tilt)
        back = smplfit_to_motion(load_smplfull(path))
        assert np.abs(back.joints() - m.joints()).max() < 1e-4, tilt


def _per_second_min_foot_height(joints: np.ndarray) -> np.ndarray:
    fy = joints[:, [7, 8, 10, 11], 1].min(1)
    return np.array([fy[s : s + 30].min() for s in range(0, len(fy) - 29, 30)])


def test_real_sample_is_upright_grounded_and_bounded(sample_motion_songs):
    for song in sample_motion_songs:
        path = song / "smplfull.json"
        if not path.exists():
            path = song / "output-smpl-3d" / "smplfull.json"
        fit = load_smplfull(path)
        assert fit.num_frames == len(json.loads(path.read_text()))
        motion = smplfit_to_motion(fit)
        j = motion.joints()
        assert (j[:, 15, 1] > j[:, 0, 1]).mean() >= 0.99, song.name
        minima = _per_second_min_foot_height(j)
        assert (np.abs(minima) <= 0.05).mean() >= 0.80, (song.name, minima)
        assert np.linalg.norm(motion.trans - motion.trans[0], axis=1).max() < 3.0, song.name
