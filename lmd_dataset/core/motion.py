"""The 151-d motion representation and the ``Motion`` container shared by the whole toolkit.

Per frame (30 fps): ``[4 foot contacts | 3 root position | 24 x 6-D rotation]``:

* contacts (0:4): 1.0 where l_ankle, r_ankle, l_foot, r_foot move less than ``CONTACT_THRESHOLD``
  metres to the next frame (EDGE's rule), else 0.0;
* root (4:7): world position of the pelvis, metres, y-up, ground at y = 0;
* rotations (7:151): per joint the first two columns of its local rotation matrix (joint 0 is the
  global orientation), joint-major: joint j occupies ``7 + 6 j : 13 + 6 j``.

Every function accepts numpy arrays or torch tensors and returns the same kind.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .easymocap import SmplFit, camera_to_world, canonicalize, load_smplfull
from .io_utils import atomic_path
from .kinematics import forward_kinematics, smpl_to_joints
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_rot6d, rot6d_to_matrix
from .skeleton import FOOT_JOINTS, FPS, NUM_JOINTS

MOTION_DIM = 151
CONTACT_SLICE = slice(0, 4)
ROOT_SLICE = slice(4, 7)
ROT_SLICE = slice(7, 151)
CONTACT_THRESHOLD = 0.01  # metres per frame at 30 fps (0.3 m/s)
#: The npz key of JustLMD's own metadata (a JSON string); AIST++ readers never look at it.
NPZ_METADATA_KEY = "justlmd_metadata"


def _to_torch(x) -> tuple[torch.Tensor, bool]:
    if isinstance(x, torch.Tensor):
        return x, False
    return torch.as_tensor(np.asarray(x)), True


def _back(x: torch.Tensor, was_numpy: bool):
    return x.detach().cpu().numpy() if was_numpy else x


def foot_contacts(joints, threshold: float = CONTACT_THRESHOLD):
    """Binary foot-contact labels (..., T, 4) from joint positions (..., T, 24, 3).

    A foot joint is in contact at frame t when it moves less than ``threshold`` metres between
    frames t and t + 1; the last frame repeats the previous frame's speed.
    """
    j, was_np = _to_torch(joints)
    feet = j[..., list(FOOT_JOINTS), :]
    if feet.shape[-3] < 2:
        return _back(torch.ones(feet.shape[:-1], dtype=j.dtype, device=j.device), was_np)
    v = (feet[..., 1:, :, :] - feet[..., :-1, :, :]).norm(dim=-1)
    v = torch.cat([v, v[..., -1:, :]], -2)
    return _back((v < threshold).to(j.dtype), was_np)


def encode_motion(poses, trans):
    """SMPL parameters -> 151-d features.

    Args:
        poses: (..., T, 72) axis-angle, joint 0 = global orientation in the y-up world.
        trans: (..., T, 3) pelvis world position, metres.
    Returns:
        (..., T, 151) float32.
    """
    p, was_np = _to_torch(poses)
    t, _ = _to_torch(trans)
    p = p.to(torch.float64 if was_np else p.dtype)
    t = t.to(p.dtype)
    if p.shape[-1] != NUM_JOINTS * 3:
        raise ValueError(f"poses must be (..., T, 72), got {tuple(p.shape)}")
    if t.shape[-1] != 3 or t.shape[:-1] != p.shape[:-1]:
        raise ValueError(f"trans must be (..., T, 3) matching poses {tuple(p.shape)}, got {tuple(t.shape)}")
    mats = axis_angle_to_matrix(p.reshape(*p.shape[:-1], NUM_JOINTS, 3))
    joints = forward_kinematics(mats, t)
    contacts = foot_contacts(joints)
    rot6d = matrix_to_rot6d(mats).reshape(*p.shape[:-1], NUM_JOINTS * 6)
    feats = torch.cat([contacts, t, rot6d], -1).to(torch.float32)
    return _back(feats, was_np)


def _check_features(f: torch.Tensor) -> None:
    if f.shape[-1] != MOTION_DIM:
        raise ValueError(f"motion features must be (..., T, {MOTION_DIM}), got {tuple(f.shape)}")


def decode_motion(features):
    """151-d features (..., T, 151) -> (poses (..., T, 72) axis-angle, trans (..., T, 3))."""
    f, was_np = _to_torch(features)
    _check_features(f)
    mats = rot6d_to_matrix(f[..., ROT_SLICE].reshape(*f.shape[:-1], NUM_JOINTS, 6))
    poses = matrix_to_axis_angle(mats).reshape(*f.shape[:-1], NUM_JOINTS * 3)
    return _back(poses, was_np), _back(f[..., ROOT_SLICE], was_np)


def features_to_joints(features):
    """151-d features (..., T, 151) -> joint positions (..., T, 24, 3); differentiable in torch."""
    f, was_np = _to_torch(features)
    _check_features(f)
    mats = rot6d_to_matrix(f[..., ROT_SLICE].reshape(*f.shape[:-1], NUM_JOINTS, 6))
    return _back(forward_kinematics(mats, f[..., ROOT_SLICE]), was_np)


def validate_smpl(poses, trans, source: str = "motion") -> None:
    """Raise ValueError naming ``source``, the field and the first bad frame on malformed input."""
    p = np.asarray(poses)
    t = np.asarray(trans)
    if p.ndim != 2 or p.shape[1] != NUM_JOINTS * 3:
        raise ValueError(f"{source}: field 'poses' must have shape (T, 72), got {p.shape}")
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError(f"{source}: field 'trans' must have shape (T, 3), got {t.shape}")
    if p.shape[0] != t.shape[0]:
        raise ValueError(f"{source}: 'poses' has {p.shape[0]} frames but 'trans' has {t.shape[0]}")
    if p.shape[0] == 0:
        raise ValueError(f"{source}: the motion has no frames")
    for name, arr in (("poses", p), ("trans", t)):
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            raise ValueError(
                f"{source}: field '{name}' is not finite (NaN or inf) at frame {int(np.argmax(bad))}"
            )


@dataclass
class Motion:
    """A SMPL motion in the canonical world (y-up, metres, ground at y = 0).

    Attributes:
        poses: (T, 72) float32 axis-angle; joint 0 is the global orientation.
        trans: (T, 3) float32 world position of the pelvis (joint 0).
        fps: frames per second (30 for JustLMD).
        betas: (10,) SMPL shape, or None; carried through exports, not used by the skeleton.
    """

    poses: np.ndarray
    trans: np.ndarray
    fps: float = FPS
    betas: np.ndarray | None = None
    _joints: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        validate_smpl(self.poses, self.trans)
        self.poses = np.asarray(self.poses, dtype=np.float32)
        self.trans = np.asarray(self.trans, dtype=np.float32)
        if self.betas is not None:
            self.betas = np.asarray(self.betas, dtype=np.float32).reshape(-1)
        if not (isinstance(self.fps, int | float) and self.fps > 0 and math.isfinite(self.fps)):
            raise ValueError(f"fps must be a positive number, got {self.fps!r}")

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])

    @property
    def duration(self) -> float:
        """Seconds covered by the frames: num_frames / fps."""
        return self.num_frames / self.fps

    def joints(self) -> np.ndarray:
        """Joint positions (T, 24, 3) float32, metres (computed once, cached)."""
        if self._joints is None:
            j = smpl_to_joints(self.poses.astype(np.float64), self.trans.astype(np.float64))
            self._joints = j.astype(np.float32)
        return self._joints

    def features(self) -> np.ndarray:
        """151-d features (T, 151) float32."""
        return encode_motion(self.poses.astype(np.float64), self.trans.astype(np.float64))

    def contacts(self) -> np.ndarray:
        """Foot contacts (T, 4) in {0, 1} for l_ankle, r_ankle, l_foot, r_foot."""
        return foot_contacts(self.joints())

    @classmethod
    def from_features(cls, features, fps: float = FPS) -> Motion:
        """Decode (T, 151) features (numpy or torch) into a Motion."""
        f = features.detach().cpu().numpy() if isinstance(features, torch.Tensor) else np.asarray(features)
        poses, trans = decode_motion(f.astype(np.float64))
        return cls(poses=poses, trans=trans, fps=fps)

    def slice(self, start: int, end: int) -> Motion:
        """Frames [start, end) as a new Motion."""
        if not 0 <= start < end <= self.num_frames:
            raise ValueError(f"slice [{start}, {end}) outside the motion's {self.num_frames} frames")
        return Motion(self.poses[start:end].copy(), self.trans[start:end].copy(), self.fps, self.betas)

    def save_npz(self, path: str | Path, metadata: dict | None = None) -> Path:
        """Write the AIST++ convention: ``smpl_poses`` (T, 72), ``smpl_trans`` (T, 3) in metres,
        ``smpl_scaling`` [1.0] (AIST++ readers divide trans by it), ``fps``, and ``betas`` when known.

        ``metadata`` (a JSON-serialisable dict, e.g. what ``justlmd generate`` records: the audio
        start ``audio_start`` in seconds, ``duration``, ``fps``, the ``lyrics`` used) is stored as
        one JSON string under :data:`NPZ_METADATA_KEY`; read it back with
        :func:`read_npz_metadata`. The write is atomic."""
        path = Path(path)
        extra = {}
        if metadata is not None:
            try:
                text = json.dumps(metadata, allow_nan=False, sort_keys=True)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"{path}: metadata must be JSON-serialisable with finite numbers ({exc})"
                ) from exc
            extra[NPZ_METADATA_KEY] = np.array(text)
        arrays = {
            "smpl_poses": self.poses,
            "smpl_trans": self.trans,
            "smpl_scaling": np.array([1.0], dtype=np.float32),
            "fps": np.array(self.fps, dtype=np.float32),
        }
        if self.betas is not None:
            arrays["betas"] = self.betas
        arrays.update(extra)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Motion:
        """Read an AIST++-style ``.npz`` (``smpl_poses``, ``smpl_trans``, optional ``smpl_scaling``
        and ``fps``; a file without ``fps`` is taken as AIST++'s 60 fps) or an EasyMocap
        ``smplfull.json`` (converted to the canonical world)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"motion file not found: {path}")
        if path.suffix.lower() == ".json":
            return smplfit_to_motion(load_smplfull(path))
        if path.suffix.lower() != ".npz":
            raise ValueError(f"{path}: expected a .npz (AIST++ keys) or an EasyMocap .json motion file")
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as exc:  # numpy raises several types for corrupt archives
            raise ValueError(f"{path}: not a readable .npz file ({exc})") from exc
        with data:
            for key in ("smpl_poses", "smpl_trans"):
                if key not in data:
                    raise ValueError(f"{path}: missing the field '{key}' (AIST++ convention)")
            poses = data["smpl_poses"].reshape(data["smpl_poses"].shape[0], -1)
            trans = data["smpl_trans"].astype(np.float64)
            if "smpl_scaling" in data:
                trans = trans / float(np.asarray(data["smpl_scaling"]).reshape(-1)[0])
            fps = float(data["fps"]) if "fps" in data else 60.0
            betas = data["betas"] if "betas" in data else None
        validate_smpl(poses, trans, str(path))
        return cls(poses=poses, trans=trans, fps=fps, betas=betas)


def smplfit_to_motion(fit: SmplFit) -> Motion:
    """EasyMocap camera-space fit (:func:`justlmd.lmd_dataset.core.easymocap.load_smplfull`) ->
    canonical ``Motion`` (y-up, levelled, ground at 0, x/z centred)."""
    poses, trans = camera_to_world(fit)
    poses, trans, _ = canonicalize(poses, trans, fit.fps)
    return Motion(poses=poses, trans=trans, fps=fit.fps, betas=fit.betas)


def read_npz_metadata(path: str | Path) -> dict:
    """The JustLMD metadata of an npz written by :meth:`Motion.save_npz` (``{}`` when it has
    none, e.g. an AIST++ file). ValueError naming the file and the key when it is not a JSON
    object."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"motion file not found: {path}")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises several types for corrupt archives
        raise ValueError(f"{path}: not a readable .npz file ({exc})") from exc
    with data:
        if NPZ_METADATA_KEY not in data:
            return {}
        raw = data[NPZ_METADATA_KEY]
    try:
        meta = json.loads(str(raw.item() if raw.ndim == 0 else raw))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: the key '{NPZ_METADATA_KEY}' is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise ValueError(
            f"{path}: the key '{NPZ_METADATA_KEY}' must hold a JSON object, got {type(meta).__name__}"
        )
    return meta
