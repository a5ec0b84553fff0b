"""EasyMocap / JustLMD ``smplfull.json`` I/O and the camera -> canonical world conversion.

The release stores, per frame, SMPL ``poses`` (72, first 3 zero), global orientation ``Rh`` and
translation ``Th`` in OpenCV camera space (x right, y down, z forward). The canonical JustLMD
world is SMPL's y-up, metres, ground at y = 0 (see ``canonicalize``).

This module works on arrays and sits below :mod:`justlmd.lmd_dataset.core.motion`: it never imports
``Motion``. To get a ``Motion`` from a file use ``Motion.load("smplfull.json")`` or
``justlmd.lmd_dataset.core.motion.smplfit_to_motion(load_smplfull(path))``; the writers take any
object with ``poses``, ``trans``, ``betas`` and ``num_frames`` (a ``Motion``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from .io_utils import atomic_path
from .kinematics import smpl_to_joints
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle
from .skeleton import FOOT_JOINTS, FPS, SMPL_PELVIS_REST

# 180 degrees about x: camera (y down, z forward) <-> world (y up, z toward the camera).
FLIP_X = np.diag([1.0, -1.0, -1.0])
DEFAULT_K = [[864.0, 0.0, 640.0], [0.0, 864.0, 360.0], [0.0, 0.0, 1.0]]


class MotionLike(Protocol):
    """What the writers read from a motion (``justlmd.lmd_dataset.core.motion.Motion`` has it)."""

    poses: np.ndarray  # (T, 72) axis-angle, canonical y-up world
    trans: np.ndarray  # (T, 3) pelvis position, metres
    betas: np.ndarray | None

    @property
    def num_frames(self) -> int: ...


@dataclass
class SmplFit:
    """One person's EasyMocap fit, exactly as stored (camera space).

    Attributes:
        betas: (10,) SMPL shape.
        poses: (T, 72) axis-angle body pose (the release keeps the first 3 at zero).
        rh: (T, 3) global orientation, axis-angle, camera space.
        th: (T, 3) translation of the SMPL origin, metres, camera space.
        K: (3, 3) camera intrinsics, or None.
        fps: frame rate (30 in the release).
        source: where it was read from, for messages.
    """

    betas: np.ndarray
    poses: np.ndarray
    rh: np.ndarray
    th: np.ndarray
    K: np.ndarray | None = None
    fps: float = FPS
    source: str = "smplfull.json"

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])


def _vector(value, n: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: expected {n} numbers, got {str(value)[:60]!r}") from exc
    if arr.size != n:
        raise ValueError(f"{where}: expected {n} numbers, got {arr.size}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{where}: contains NaN or inf")
    return arr


def parse_smplfull(data, source: str = "smplfull.json", person_id: str | int | None = None) -> SmplFit:
    """Validate a loaded ``smplfull.json`` dict and extract one person's fit.

    Raises ValueError naming ``source`` and the frame on a missing frame, an empty or ambiguous
    person list, or a malformed/non-finite field.
    """
    if not isinstance(data, dict) or not data:
        raise ValueError(f"{source}: expected a non-empty JSON object keyed by frame index")
    try:
        frames = sorted((int(k), k) for k in data)
    except ValueError as exc:
        raise ValueError(f"{source}: frame keys must be zero-padded integers like '000000'") from exc
    for expect, (idx, key) in enumerate(frames):
        if idx != expect:
            raise ValueError(
                f"{source}: frame {expect:06d} is missing (next key is {key!r}); frames must have no gaps"
            )
    betas = None
    poses, rh, th = [], [], []
    K = None
    for _idx, key in frames:
        entry = data[key]
        where = f"{source}: frame {key}"
        annots = entry.get("annots") if isinstance(entry, dict) else None
        if not annots:
            raise ValueError(f"{where}: no person in 'annots'")
        if person_id is None:
            if len(annots) > 1:
                raise ValueError(f"{where}: {len(annots)} people and no person id chosen")
            person = annots[0]
        else:
            matches = [a for a in annots if str(a.get("id")) == str(person_id)]
            if not matches:
                raise ValueError(f"{where}: person id {person_id!r} not present")
            person = matches[0]
        for field_name in ("poses", "Rh", "Th", "shapes"):
            if field_name not in person:
                raise ValueError(f"{where}: missing field '{field_name}'")
        poses.append(_vector(person["poses"], 72, f"{where} field 'poses'"))
        rh.append(_vector(person["Rh"], 3, f"{where} field 'Rh'"))
        th.append(_vector(person["Th"], 3, f"{where} field 'Th'"))
        if betas is None:
            betas = _vector(person["shapes"], 10, f"{where} field 'shapes'")
        if K is None and "K" in entry:
            K = np.asarray(entry["K"], dtype=np.float64)
    return SmplFit(betas=betas, poses=np.stack(poses), rh=np.stack(rh), th=np.stack(th), K=K, source=source)


def load_smplfull(path: str | Path, person_id: str | int | None = None) -> SmplFit:
    """Read and validate an EasyMocap ``smplfull.json`` (see ``parse_smplfull``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from exc
    return parse_smplfull(data, source=str(path), person_id=person_id)


def camera_to_world(fit: SmplFit) -> tuple[np.ndarray, np.ndarray]:
    """Camera-space fit -> (poses (T, 72) with the global orientation folded into joint 0,
    trans (T, 3) pelvis position) in a y-up frame (not yet levelled or grounded)."""
    r_body = axis_angle_to_matrix(torch.as_tensor(fit.poses[:, :3]))
    r_h = axis_angle_to_matrix(torch.as_tensor(fit.rh))
    flip = torch.as_tensor(FLIP_X)
    r_world = flip @ r_h @ r_body
    poses = fit.poses.copy()
    poses[:, :3] = matrix_to_axis_angle(r_world).numpy()
    pelvis = (r_world @ torch.as_tensor(SMPL_PELVIS_REST)).numpy() + fit.th @ FLIP_X.T
    return poses, pelvis


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation matrix taking unit vector a onto unit vector b."""
    v = np.cross(a, b)
    s, c = np.linalg.norm(v), float(np.dot(a, b))
    if s < 1e-15:
        return np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / s
    ang = math.atan2(s, c)
    return np.eye(3) + math.sin(ang) * k + (1 - math.cos(ang)) * (k @ k)


def _ground_points(joints: np.ndarray, fps: float) -> np.ndarray:
    """The lowest foot-joint point (x, y, z) of every 1 s window: (num_seconds, 3).

    Per-second minima are what "the feet touch the ground" means for a dancer (some foot is down
    at least once a second); they are far less noisy than per-frame contacts in monocular fits.
    """
    feet = joints[:, list(FOOT_JOINTS)]
    win = max(1, int(round(fps)))
    pts = []
    for s in range(0, len(feet), win):
        w = feet[s : s + win].reshape(-1, 3)
        pts.append(w[int(np.argmin(w[:, 1]))])
    return np.asarray(pts)


def _fit_floor(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Robust least-squares plane y = a x + b z + c through ground points (3 trimming rounds at
    2.5 robust sigmas); slopes are only fitted along directions with >= 10 cm of spread.
    Returns the unit normal and the slope (a, b)."""
    keep = np.ones(len(points), bool)
    slope = np.zeros(2)
    for _ in range(4):
        p = points[keep]
        if len(p) < 4:
            break
        xz = p[:, [0, 2]] - p[:, [0, 2]].mean(0)
        evals, evecs = np.linalg.eigh(np.cov(xz.T) + 1e-12 * np.eye(2))
        dirs = evecs[:, evals > 0.10**2]
        A = np.concatenate([xz @ dirs, np.ones((len(p), 1))], 1)
        coef, *_ = np.linalg.lstsq(A, p[:, 1], rcond=None)
        slope = dirs @ coef[:-1] if dirs.shape[1] else np.zeros(2)
        res = points[:, 1] - (points[:, [0, 2]] - p[:, [0, 2]].mean(0)) @ slope - coef[-1]
        # A 2 mm floor on sigma: on exact (synthetic) contacts the robust sigma is ~0.1 mm and
        # trimming at 2.5 sigma would keep a few bunched points that no longer fix the tilt.
        sigma = max(1.4826 * float(np.median(np.abs(res[keep]))), 0.002)
        keep = np.abs(res) < 2.5 * sigma
    normal = np.array([-slope[0], 1.0, -slope[1]])
    return normal / np.linalg.norm(normal), slope


def _floor_height(heights: np.ndarray, tol: float = 0.05) -> float:
    """The floor height that puts the most per-second minima within +-tol (consensus, robust to
    jumps and to the depth drift of monocular fits); the middle of the best plateau."""
    grid = np.linspace(heights.min(), heights.max(), 401)
    counts = (np.abs(heights[None, :] - grid[:, None]) <= tol).sum(1)
    best = grid[counts == counts.max()]
    return float(np.median(best))


def canonicalize(
    poses: np.ndarray, trans: np.ndarray, fps: float = FPS
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Level, ground and centre a y-up motion; idempotent.

    1. Ground plane: a robust least-squares plane through the lowest foot joint of every second,
       re-fitted until the residual tilt is below 1e-9 rad; the whole motion is rotated about
       the origin so that plane is horizontal (the release's cameras are tilted by 1-12 deg).
    2. Floor: y is shifted so that the most per-second foot minima lie within +-5 cm of y = 0
       (joint centres, not mesh soles: there is no body mesh).
    3. The mean pelvis x/z over the sequence is moved to 0.

    Returns (poses, trans, info) with info = {"tilt_deg", "floor_shift", "xz_shift"}.
    """
    poses = np.asarray(poses, dtype=np.float64).copy()
    trans = np.asarray(trans, dtype=np.float64).copy()
    total = np.eye(3)
    for _ in range(8):
        joints = smpl_to_joints(poses, trans)
        normal, _ = _fit_floor(_ground_points(joints, fps))
        rot = _rotation_between(normal, np.array([0.0, 1.0, 0.0]))
        angle = math.acos(min(1.0, max(-1.0, normal[1])))
        if angle < 1e-9:
            break
        go = axis_angle_to_matrix(torch.as_tensor(poses[:, :3])).numpy()
        poses[:, :3] = matrix_to_axis_angle(torch.as_tensor(rot @ go)).numpy()
        trans = trans @ rot.T
        total = rot @ total
    joints = smpl_to_joints(poses, trans)
    floor = _floor_height(_ground_points(joints, fps)[:, 1])
    xz = trans[:, [0, 2]].mean(0)
    trans[:, 1] -= floor
    trans[:, 0] -= xz[0]
    trans[:, 2] -= xz[1]
    tilt = math.degrees(math.acos(min(1.0, total[1, 1])))
    return poses, trans, {"tilt_deg": tilt, "floor_shift": floor, "xz_shift": xz.tolist()}


def motion_to_smplfull(
    motion: MotionLike,
    camera_distance: float = 2.5,
    camera_height: float = 1.0,
    tilt_deg: float = 0.0,
    person_id: str = "0",
    K=None,
) -> dict:
    """Canonical motion -> ``smplfull.json`` dict in camera space (the release's schema).

    The camera looks along world -z from ``(0, camera_height, camera_distance)`` (relative to the
    dancer's mean position), pitched down by ``tilt_deg``.
    """
    t = math.radians(tilt_deg)
    # World -> camera: pitch the scene, move it in front of the camera, flip to y-down/z-forward.
    pitch = np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])
    offset = np.array([0.0, -camera_height, -camera_distance])
    go = axis_angle_to_matrix(torch.as_tensor(motion.poses[:, :3].astype(np.float64))).numpy()
    r_cam = FLIP_X @ pitch @ go  # (T, 3, 3)
    pelvis_cam = ((motion.trans.astype(np.float64) @ pitch.T) + offset) @ FLIP_X.T
    th = pelvis_cam - r_cam @ SMPL_PELVIS_REST
    rh = matrix_to_axis_angle(torch.as_tensor(r_cam)).numpy()
    body = motion.poses.astype(np.float64).copy()
    body[:, :3] = 0.0
    betas = motion.betas if motion.betas is not None else np.zeros(10)
    shapes = [[round(float(b), 7) for b in betas]]
    K = DEFAULT_K if K is None else np.asarray(K).tolist()
    out = {}
    for f in range(motion.num_frames):
        out[f"{f:06d}"] = {
            "K": K,
            "R": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            "T": [[0.0], [0.0], [0.0]],
            "annots": [
                {
                    "id": person_id,
                    "shapes": shapes,
                    "poses": [body[f].tolist()],
                    "Rh": [rh[f].tolist()],
                    "Th": [th[f].tolist()],
                }
            ],
        }
    return out


def write_smplfull(path: str | Path, motion: MotionLike, **kwargs) -> Path:
    """Write ``motion`` as an EasyMocap ``smplfull.json`` (atomic). kwargs: see ``motion_to_smplfull``."""
    path = Path(path)
    data = motion_to_smplfull(motion, **kwargs)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data), encoding="utf-8")
    return path
