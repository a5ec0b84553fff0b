"""LMD-Synth dance: SMPL motion (30 fps, y-up, ground at y = 0) that dances to a planned song.

How it is built (all times on the song's beat grid, see ``lmd_dataset.synth.music``):

* **Timing.** Every frame has a beat phase ``phi`` (beats since beat 0). The whole body moves on a
  *warped* phase ``phi_w = floor(phi) + e(frac(phi))`` where ``e`` eases in and out of each beat
  (a per-song mix of linear and smootherstep): all joints slow down on the beat and move fastest
  between beats, so the local minima of joint speed (the "motion beats") fall on the music's beats.
* **Legs.** A repertoire of 2-bar moves (bounce, sway, step-touch, knee lifts, kicks, march,
  grapevine-ish side steps, jumping jacks, a stepping turn) gives, for every beat, where each
  foot is planted (or held in the air), how the weight is shared and how deep the knees dip.
  Feet travel between beats on an eased arc and land on the beat; a planted foot does not move
  at all. The pelvis follows the weight and dips on every beat (knee bends whose bottoms are on
  the beats). Analytic two-bone IK on the exact skeleton offsets solves hip and knee so each
  ankle sits exactly on its target (the pelvis is lowered where a target would be out of
  reach), and the ankle keeps the foot flat and pointing where it was planted, so planted feet
  do not slide. Between phrases the dancer may travel to another spot of the stage (alternately
  front and back), which also gives the floor fit of a tilted camera something to fit.
* **Upper body.** Arm patterns (swings, pumps, side sways, elbow grooves, hands on hips,
  shimmies) and spine/head grooves are key poses on the beats, interpolated by Catmull-Rom
  splines in the warped phase. During a lyric line with a gesture keyword the upper body
  performs that gesture (:func:`gesture_keys`; "down" also tips the pelvis forward) for the
  line's whole duration, blended in and out over ``BLEND_FRAMES`` frames centred on the line's
  boundaries; the legs keep dancing (no turns under gesture lines).
* **Variation.** Each song draws a style: stance, step sizes, bounce depth, arm amplitude and
  elbow bend, the easing sharpness, lean, the moves and arm patterns per section (repeated
  sections repeat their choreography), gesture pose jitter, and slow "breathing" noise.

Joint angles stay in human ranges (knee 0-130 deg of flexion, elbow 0-150 deg). Arms are posed
in the chest's frame (x left, y up, z forward) by direction (:class:`Arm`) or by where the wrist
should be (:func:`reach`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import torch

from ..rotations import (
    axis_angle_to_matrix,
    axis_angle_to_quaternion,
    euler_to_matrix,
    matrix_to_axis_angle,
    quaternion_slerp,
    quaternion_to_axis_angle,
)
from ..skeleton import FPS, NUM_JOINTS, REST_OFFSETS
from .lyrics import SynthLine
from .music import SongPlan

BLEND_FRAMES = 6  # gesture blend in/out, centred on the line boundary
HIP_FLEX_DOWN = 35.0  # degrees the pelvis tips forward for "down" (the spine bends the rest)
ANKLE_HEIGHT = 0.085  # ankle joint above the floor with the foot flat (toe joint ~2.5 cm up)

# Joint indices
PELVIS, L_HIP, R_HIP, SPINE1, L_KNEE, R_KNEE, SPINE2, L_ANKLE, R_ANKLE, SPINE3 = range(10)
L_FOOT, R_FOOT, NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER = range(10, 18)
L_ELBOW, R_ELBOW, L_WRIST, R_WRIST, L_HAND, R_HAND = range(18, 24)
UPPER_JOINTS = (SPINE1, SPINE2, SPINE3, NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER,
                L_ELBOW, R_ELBOW, L_WRIST, R_WRIST, L_HAND, R_HAND)  # fmt: skip

_OFF = REST_OFFSETS


# ----------------------------------------------------------------------------------------------
# Small rotation helpers (numpy in and out); all go through lmd_dataset.rotations.


def _axis_batch(axis: str, a) -> np.ndarray:
    """Rotations (..., 3, 3) by angles ``a`` (radians) about one axis ("X", "Y" or "Z")."""
    a = torch.as_tensor(np.asarray(a, dtype=np.float64))
    angles = torch.zeros(*a.shape, 3, dtype=torch.float64)
    angles[..., 0] = a
    order = axis + "".join(c for c in "XYZ" if c != axis)
    return euler_to_matrix(angles, order).numpy()


def _rx_batch(a) -> np.ndarray:
    return _axis_batch("X", a)


def _ry_batch(a) -> np.ndarray:
    return _axis_batch("Y", a)


def _rz_batch(a) -> np.ndarray:
    return _axis_batch("Z", a)


def _rx(a: float) -> np.ndarray:
    return _rx_batch(a)


def _ry(a: float) -> np.ndarray:
    return _ry_batch(a)


def _rz(a: float) -> np.ndarray:
    return _rz_batch(a)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _to_aa(m: np.ndarray) -> np.ndarray:
    return matrix_to_axis_angle(torch.as_tensor(m, dtype=torch.float64)).numpy()


def _to_mat(aa: np.ndarray) -> np.ndarray:
    return axis_angle_to_matrix(torch.as_tensor(aa, dtype=torch.float64)).numpy()


def _frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Orthonormal frame (columns) from a primary direction ``a`` and a secondary ``b``."""
    a = _unit(a)
    b = b - np.sum(a * b, -1, keepdims=True) * a
    b = _unit(b)
    c = np.cross(a, b)
    return np.stack([a, b, c], -1)


# ----------------------------------------------------------------------------------------------
# Arm posing by direction


@dataclass(frozen=True)
class Arm:
    """An arm pose in the chest frame (x left, y up, z forward).

    Attributes:
        up: direction of the upper arm (shoulder -> elbow), need not be unit.
        bend: elbow flexion, degrees (0 = straight).
        toward: direction the forearm bends toward (projected perpendicular to ``up``).
        wrist: extra wrist flexion, degrees (the hand follows the forearm when 0).
    """

    up: tuple[float, float, float]
    bend: float
    toward: tuple[float, float, float] = (0.0, 0.0, 1.0)
    wrist: float = 0.0


# Shoulder joints in the chest (spine3) frame with the collars at rest.
_SHOULDER_IN_CHEST = {"L": _OFF[L_COLLAR] + _OFF[L_SHOULDER], "R": _OFF[R_COLLAR] + _OFF[R_SHOULDER]}
# The body-frame origin of the gesture detectors: the shoulders' midpoint.
_SHOULDER_MID = 0.5 * (_SHOULDER_IN_CHEST["L"] + _SHOULDER_IN_CHEST["R"])


def reach(side: str, wrist: tuple[float, float, float], elbow_hint: tuple[float, float, float],
          wrist_flex: float = 0.0) -> Arm:  # fmt: skip
    """The arm that puts the wrist at ``wrist`` (metres, chest frame, relative to the shoulders'
    midpoint: x left, y up, z forward), with the elbow pushed toward ``elbow_hint``.

    Two-bone IK on the rest bone lengths; a target out of reach gives the straight arm toward it.
    """
    sh = _SHOULDER_IN_CHEST[side] - _SHOULDER_MID
    el, wr = (L_ELBOW, L_WRIST) if side == "L" else (R_ELBOW, R_WRIST)
    l1, l2 = float(np.linalg.norm(_OFF[el])), float(np.linalg.norm(_OFF[wr]))
    v = np.asarray(wrist, dtype=np.float64) - sh
    d = float(np.clip(np.linalg.norm(v), abs(l1 - l2) + 1e-3, l1 + l2 - 1e-4))
    u = v / np.linalg.norm(v)
    # Angle at the shoulder between the shoulder->wrist line and the upper arm.
    cos_a = (l1 * l1 + d * d - l2 * l2) / (2 * l1 * d)
    alpha = math.acos(float(np.clip(cos_a, -1.0, 1.0)))
    h = np.asarray(elbow_hint, dtype=np.float64)
    h = h - np.dot(h, u) * u
    if np.linalg.norm(h) < 1e-6:
        h = np.array([0.0, -1.0, 0.0]) - u[1] * u
    h = _unit(h)
    up = math.cos(alpha) * u + math.sin(alpha) * h
    elbow = sh + l1 * up
    fore = np.asarray(wrist, dtype=np.float64) - elbow if np.linalg.norm(v) <= l1 + l2 else u
    bend = math.degrees(math.acos(float(np.clip(np.dot(_unit(fore), up), -1.0, 1.0))))
    toward = _unit(fore) - np.dot(_unit(fore), up) * up
    if np.linalg.norm(toward) < 1e-6:
        toward = h
    return Arm(tuple(up), bend, tuple(toward), wrist_flex)


def _arm_rotations(side: str, arm: Arm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local rotation matrices (shoulder, elbow, wrist) for ``arm``; the collar is identity."""
    el = L_ELBOW if side == "L" else R_ELBOW
    wr = L_WRIST if side == "L" else R_WRIST
    a0 = _unit(_OFF[el])  # rest upper-arm direction (offset shoulder -> elbow)
    n0 = _unit(np.cross(a0, [0.0, 0.0, 1.0]))  # rest flexion axis: bending it swings the forearm forward
    a = _unit(arm.up)
    d = np.asarray(arm.toward, dtype=np.float64)
    d = d - np.dot(d, a) * a
    if np.linalg.norm(d) < 1e-6:
        d = np.array([0.0, 0.0, 1.0]) - a[2] * a
    d = _unit(d)
    n = _unit(np.cross(a, d))
    f0 = np.stack([a0, n0, np.cross(a0, n0)], -1)
    f1 = np.stack([a, n, np.cross(a, n)], -1)
    r_sh = f1 @ f0.T
    theta = math.radians(arm.bend)
    r_el = _to_mat(n0 * theta)
    # Wrist flexion about the same axis family keeps the hand in the forearm's bending plane.
    r_wr = _to_mat(_unit(np.cross(_unit(_OFF[wr]), [0.0, 0.0, 1.0])) * math.radians(arm.wrist))
    return r_sh, r_el, r_wr


@dataclass(frozen=True)
class UpperPose:
    """A key pose of the upper body: arms plus spine/neck/head angles (degrees).

    ``spine`` = (pitch forward, roll to the left, yaw to the left) spread over the 3 spine joints;
    ``neck`` = (pitch, roll, yaw) split between neck and head; ``collars`` = shrug (degrees up).
    """

    left: Arm
    right: Arm
    spine: tuple[float, float, float] = (0.0, 0.0, 0.0)
    neck: tuple[float, float, float] = (0.0, 0.0, 0.0)
    collars: float = 0.0


def upper_pose_matrices(pose: UpperPose) -> np.ndarray:
    """(24, 3, 3) local rotations: identity except the upper-body joints of ``pose``."""
    return _upper_pose_matrices(pose).copy()


@functools.lru_cache(maxsize=4096)
def _upper_pose_matrices(pose: UpperPose) -> np.ndarray:
    r = np.tile(np.eye(3), (NUM_JOINTS, 1, 1))
    pitch, roll, yaw = (math.radians(v) for v in pose.spine)
    for j, share in ((SPINE1, 0.3), (SPINE2, 0.35), (SPINE3, 0.35)):
        r[j] = _ry(yaw * share) @ _rx(pitch * share) @ _rz(-roll * share)
    npitch, nroll, nyaw = (math.radians(v) for v in pose.neck)
    r[NECK] = _ry(nyaw * 0.5) @ _rx(npitch * 0.5) @ _rz(-nroll * 0.5)
    r[HEAD] = _ry(nyaw * 0.5) @ _rx(npitch * 0.5) @ _rz(-nroll * 0.5)
    shrug = math.radians(pose.collars)
    r[L_COLLAR] = _rz(shrug)
    r[R_COLLAR] = _rz(-shrug)
    # Arms are authored in the chest frame; the collar's own rotation is undone at the shoulder.
    for side, arm, col, sh, el, wr in (
        ("L", pose.left, L_COLLAR, L_SHOULDER, L_ELBOW, L_WRIST),
        ("R", pose.right, R_COLLAR, R_SHOULDER, R_ELBOW, R_WRIST),
    ):
        r_sh, r_el, r_wr = _arm_rotations(side, arm)
        r[sh] = r[col].T @ r_sh
        r[el] = r_el
        r[wr] = r_wr
    return r


def _mirror_arm(arm: Arm) -> Arm:
    ux, uy, uz = arm.up
    tx, ty, tz = arm.toward
    return Arm((-ux, uy, uz), arm.bend, (-tx, ty, tz), arm.wrist)


def mirror_pose(pose: UpperPose) -> UpperPose:
    """Left-right mirror image of an upper-body pose."""
    p, r, y = pose.spine
    np_, nr, ny = pose.neck
    return UpperPose(
        _mirror_arm(pose.right), _mirror_arm(pose.left), (p, -r, -y), (np_, -nr, -ny), pose.collars
    )


# ----------------------------------------------------------------------------------------------
# Repertoire: arm patterns and gestures as key poses on the beats


def _scale_arm(arm: Arm, rest: Arm, k: float) -> Arm:
    """Interpolate an arm's parameters between a rest arm (k=0) and ``arm`` (k=1)."""
    up = tuple(r + k * (a - r) for a, r in zip(arm.up, rest.up))
    toward = tuple(r + k * (a - r) for a, r in zip(arm.toward, rest.toward))
    return Arm(up, rest.bend + k * (arm.bend - rest.bend), toward, arm.wrist)


REST_L = Arm((0.12, -1.0, 0.05), 20.0, (0.0, 0.0, 1.0))
REST_R = _mirror_arm(REST_L)


def arm_pattern(name: str, amp: float, elbow: float) -> tuple[list[UpperPose], int]:
    """Base arm pattern ``name``: (key poses, keys per beat). ``amp`` scales the excursion,
    ``elbow`` (degrees) is added to the elbow bend."""

    def A(up, bend, toward=(0, 0, 1), wrist=0.0) -> Arm:
        return Arm(tuple(up), bend + elbow, tuple(toward), wrist)

    if name == "swing":
        fwd = A((0.12, -0.95, 0.38 * amp), 40)
        back = A((0.12, -0.97, -0.3 * amp), 15)
        k0 = UpperPose(fwd, _mirror_arm(back), spine=(2, 0, -6 * amp), neck=(6, 0, 0))
        return [k0, mirror_pose(k0)], 1
    if name == "pump":
        low = A((0.22, -0.9, 0.35), 55 + 25 * amp, (0, 1, 0.3))
        high = A((0.28, -0.75, 0.4), 105 + 20 * amp, (0, 1, 0.2))
        k0 = UpperPose(low, _mirror_arm(high), spine=(4, 2, 0), neck=(8, 0, 0))
        return [k0, mirror_pose(k0)], 1
    if name == "side_sway":
        k0 = UpperPose(A((0.45 * amp + 0.12, -0.9, 0.15), 30), A((-0.05, -0.95, 0.25), 35),
                       spine=(2, 6 * amp, 0), neck=(4, -4, 0))  # fmt: skip
        return [k0, mirror_pose(k0)], 1
    if name == "elbows":
        k0 = UpperPose(A((0.22, -0.95, 0.05), 90, (0, 0.3, 1)), A((-0.22, -0.95, 0.05), 90, (0, 0.3, 1)),
                       spine=(5, 0, 0), neck=(10, 0, 0), collars=-4)  # fmt: skip
        k1 = UpperPose(A((0.28, -0.9, -0.12 * amp), 80, (0, 0.3, 1)), A((-0.28, -0.9, -0.12 * amp), 80, (0, 0.3, 1)),
                       spine=(0, 0, 0), neck=(0, 0, 0), collars=6)  # fmt: skip
        return [k0, k1], 1
    if name == "hips":
        hl = A((0.75, -0.65, -0.2), 105, (-0.6, 0.0, 0.8), 10)
        k0 = UpperPose(hl, _mirror_arm(hl), spine=(3, 4 * amp, 0), neck=(8, 3, 0), collars=-2)
        k1 = UpperPose(hl, _mirror_arm(hl), spine=(0, -4 * amp, 0), neck=(0, -3, 0), collars=8)
        return [k0, k1], 1
    if name == "shimmy":
        base = A((0.2, -0.95, 0.15), 60, (0, 0.4, 1))
        k0 = UpperPose(base, _mirror_arm(base), spine=(3, 0, 10 * amp), neck=(4, 0, -6))
        return [k0, mirror_pose(k0)], 1
    raise ValueError(f"unknown arm pattern {name!r}")


ARM_PATTERNS = ("swing", "pump", "side_sway", "elbows", "hips", "shimmy")


def gesture_keys(gesture: str, jitter: np.ndarray, amp: float = 1.0) -> list[UpperPose]:
    """Key poses (one per beat, alternating) of the upper-body gesture called by a keyword.

    ``jitter`` (6,) in [-1, 1] perturbs the pose (per song and line) so no two performances are
    identical; ``amp`` scales the rhythmic part.
    """
    j = np.asarray(jitter, dtype=np.float64)
    down_arm_l = Arm((0.13 + 0.04 * j[0], -1.0, 0.08), 18.0 + 6 * j[1], (0, 0, 1))
    down_arm_r = _mirror_arm(down_arm_l)
    if gesture == "up":
        sx, sz = 0.30 + 0.05 * j[0], 0.05 + 0.04 * j[1]
        hi = UpperPose(reach("L", (sx, 0.50, sz), (1, 0, 0)), reach("R", (-sx, 0.50, sz), (-1, 0, 0)),
                       spine=(-5, 0, 0), neck=(-14 + 4 * j[3], 0, 0), collars=16)  # fmt: skip
        lo_y = 0.50 - 0.10 * amp
        lo = UpperPose(reach("L", (sx - 0.02, lo_y, sz + 0.03), (1, 0, 0)), reach("R", (-sx + 0.02, lo_y, sz + 0.03), (-1, 0, 0)),
                       spine=(-3, 0, 0), neck=(-10 + 4 * j[3], 0, 0), collars=12)  # fmt: skip
        return [hi, lo]
    if gesture == "down":
        pitch = 40 + 5 * j[0]
        # Hands reaching down toward the knees while the chest is pitched forward by ``pitch``:
        # the world's down direction in the chest frame, tipped a little forward.
        c, s = math.cos(math.radians(pitch)), math.sin(math.radians(pitch))
        dn = np.array([0.0, -c, s]) * 0.5 + np.array([0.0, 0.05, 0.12])
        l_arm = reach("L", (0.12 + 0.03 * j[1], dn[1], dn[2]), (1, 0, -0.5))
        k0 = UpperPose(l_arm, _mirror_arm(l_arm), spine=(pitch + 5 * amp, 0, 0), neck=(-pitch * 0.5, 0, 0))
        l_arm1 = reach("L", (0.12 + 0.03 * j[1], dn[1] + 0.06 * amp, dn[2]), (1, 0, -0.5))
        k1 = UpperPose(l_arm1, _mirror_arm(l_arm1), spine=(pitch - 4 * amp, 0, 0), neck=(-pitch * 0.55, 0, 0))
        return [k0, k1]
    if gesture == "clap":
        y, z = -0.12 + 0.04 * j[0], 0.36 + 0.03 * j[1]
        hint = (1, -1, 0)
        closed = UpperPose(reach("L", (0.025, y, z), hint), reach("R", (-0.025, y, z), (-1, -1, 0)),
                           spine=(6, 0, 0), neck=(6, 0, 0))  # fmt: skip
        w = 0.15 + 0.03 * amp
        open_ = UpperPose(reach("L", (w, y + 0.03, z - 0.04), hint), reach("R", (-w, y + 0.03, z - 0.04), (-1, -1, 0)),
                          spine=(2, 0, 0), neck=(0, 0, 0))  # fmt: skip
        return [closed, open_]
    if gesture == "wave":
        x, y = -0.40 - 0.04 * j[0], 0.45 + 0.04 * j[1]
        sw = 0.12 + 0.03 * amp
        hint = (-1, -0.4, 0)
        k0 = UpperPose(
            down_arm_l,
            reach("R", (x - sw, y - 0.04, 0.08), hint),
            spine=(0, 6, 0),
            neck=(-4, 6 * j[3], 0),
            collars=4,
        )
        k1 = UpperPose(
            down_arm_l,
            reach("R", (x + sw, y, 0.08), hint),
            spine=(0, 5, 0),
            neck=(-4, 6 * j[3], 0),
            collars=4,
        )
        return [k0, k1]
    if gesture == "point":
        x, y = -0.12 - 0.04 * j[0], 0.02 + 0.04 * j[1]
        hint = (-1, -1, 0)
        k0 = UpperPose(
            down_arm_l, reach("R", (x, y, 0.52), hint), spine=(2, 0, -8 - 3 * j[2]), neck=(0, 0, 6)
        )
        k1 = UpperPose(
            down_arm_l,
            reach("R", (x, y + 0.07 * amp, 0.50), hint),
            spine=(2, 0, -6 - 3 * j[2]),
            neck=(-4, 0, 6),
        )
        return [k0, k1]
    if gesture == "no":
        # Forearms crossed in an X in front of the chest (left in front), head shaking.
        y = -0.12 + 0.03 * j[0]
        l_arm = reach("L", (-0.17, y, 0.30), (1, -0.6, 0))
        r_arm = reach("R", (0.17, y + 0.04, 0.22), (-1, -0.6, 0))
        k0 = UpperPose(l_arm, r_arm, spine=(4, 0, 0), neck=(2, 0, 22 + 5 * j[2]))
        k1 = UpperPose(l_arm, r_arm, spine=(4, 0, 0), neck=(2, 0, -22 - 5 * j[2]))
        return [k0, k1]
    if gesture == "fly":
        y = 0.02 + 0.04 * j[0]
        f = 0.10 * amp
        hi = UpperPose(reach("L", (0.69, y + f, 0.03 * j[1]), (0, 1, 0), -12), reach("R", (-0.69, y + f, 0.03 * j[1]), (0, 1, 0), -12),
                       spine=(-3, 0, 0), neck=(-6, 0, 0), collars=8)  # fmt: skip
        lo = UpperPose(reach("L", (0.68, y - f, 0.03 * j[1]), (0, 1, 0), 12), reach("R", (-0.68, y - f, 0.03 * j[1]), (0, 1, 0), 12),
                       spine=(2, 0, 0), neck=(0, 0, 0), collars=0)  # fmt: skip
        return [hi, lo]
    if gesture == "left":
        y, z = 0.0 + 0.03 * j[0], 0.08 + 0.04 * j[1]
        k0 = UpperPose(
            reach("L", (0.70, y, z), (0, -1, 0)), down_arm_r, spine=(0, -4, 8 + 3 * j[2]), neck=(0, 0, 32)
        )
        k1 = UpperPose(
            reach("L", (0.69, y + 0.05 * amp, z), (0, -1, 0)),
            down_arm_r,
            spine=(0, -4, 6 + 3 * j[2]),
            neck=(-4, 0, 30),
        )
        return [k0, k1]
    raise ValueError(f"unknown gesture {gesture!r}")


# ----------------------------------------------------------------------------------------------
# Leg moves: per beat, where each foot goes


@dataclass(frozen=True)
class Step:
    """What happens on one beat of a leg move (positions in the dancer frame: x left, z forward).

    ``foot``: "L", "R", "B" (both: a jump, ``to`` for the left foot and ``to_r`` for the right)
    or None (no foot moves); ``to``: target (x, z) of that foot; ``air``: height the foot is held
    at on the beat (0 = planted); ``arc``: lift height while travelling (for a jump, the flight
    height of the whole body); ``weight``: share of the body over the left foot on the beat;
    ``bounce``: knee-dip factor; ``turn``: heading change over this beat, degrees.
    """

    foot: str | None = None
    to: tuple[float, float] = (0.0, 0.0)
    air: float = 0.0
    arc: float = 0.0
    weight: float = 0.5
    bounce: float = 1.0
    turn: float = 0.0
    to_r: tuple[float, float] = (0.0, 0.0)


LEG_MOVES = ("bounce", "sway", "step_touch", "knee_lift", "kick", "march", "grapevine", "jack", "turn")


def leg_move(name: str, st: DanceStyle) -> list[Step]:
    """The 8 beats (2 bars) of a leg move, starting and ending in the home stance."""
    w, c, t, s, arc = st.stance, st.step_c, 0.09, st.side_step, st.arc
    if name == "bounce":
        return [Step(weight=0.42 if k % 2 == 0 else 0.58, bounce=1.0) for k in range(8)]
    if name == "sway":
        return [Step(weight=0.22 if k % 2 == 0 else 0.78, bounce=0.6) for k in range(8)]
    if name == "step_touch":
        return [
            Step("R", (-c - t, 0), arc=arc, weight=0.25),
            Step("L", (-c + t, 0), arc=arc * 0.6, weight=0.3),
            Step("L", (c + t, 0), arc=arc, weight=0.75),
            Step("R", (c - t, 0), arc=arc * 0.6, weight=0.7),
            Step("R", (-c - t, 0), arc=arc, weight=0.25),
            Step("L", (-c + t, 0), arc=arc * 0.6, weight=0.3),
            Step("L", (w, 0), arc=arc, weight=0.65),
            Step("R", (-w, 0), arc=arc * 0.6, weight=0.5),
        ]
    if name == "knee_lift":
        h = st.knee_lift
        out = []
        for _ in range(2):
            out += [
                Step("L", (w * 0.7, 0.14), air=h, weight=0.22, bounce=0.7),
                Step("L", (w, 0), weight=0.5, bounce=1.0),
                Step("R", (-w * 0.7, 0.14), air=h, weight=0.78, bounce=0.7),
                Step("R", (-w, 0), weight=0.5, bounce=1.0),
            ]
        return out
    if name == "kick":
        h = 0.12 + 0.5 * (st.knee_lift - 0.2)
        out = []
        for _ in range(2):
            out += [
                Step("L", (w, 0.32), air=h, weight=0.2, bounce=0.6),
                Step("L", (w, 0), weight=0.5, bounce=1.0),
                Step("R", (-w, 0.32), air=h, weight=0.8, bounce=0.6),
                Step("R", (-w, 0), weight=0.5, bounce=1.0),
            ]
        return out
    if name == "march":
        return [
            Step(
                "L" if k % 2 == 0 else "R",
                (w if k % 2 == 0 else -w, 0),
                arc=arc * 1.3,
                weight=0.38 if k % 2 == 0 else 0.62,
            )
            for k in range(8)
        ]
    if name == "grapevine":
        return [
            Step("R", (-w - s, 0), arc=arc, weight=0.25),
            Step("L", (-w - s + 0.16, -0.11), arc=arc, weight=0.6),
            Step("R", (-w - 2 * s, 0), arc=arc, weight=0.25),
            Step("L", (-w - 2 * s + 2 * t, 0), arc=arc * 0.6, weight=0.3),
            Step("L", (w - s, 0), arc=arc, weight=0.75),
            Step("R", (w - s - 2 * t, 0), arc=arc * 0.6, weight=0.6),
            Step("L", (w, 0), arc=arc, weight=0.7),
            Step("R", (-w, 0), arc=arc * 0.6, weight=0.5),
        ]
    if name == "jack":
        # Jumping jacks with the legs only: jump the feet apart, jump them together, twice; then
        # a bar of bounces to breathe.
        o, h = 0.12 + 0.3 * (w - 0.11), 0.05 + 0.3 * (arc - 0.05)
        apart = Step("B", (w + o, 0.0), arc=h, bounce=0.6, to_r=(-w - o, 0.0))
        home = Step("B", (w, 0.0), arc=h, bounce=1.0, to_r=(-w, 0.0))
        return [apart, home, apart, home] + [Step(weight=0.42 if k % 2 == 0 else 0.58) for k in range(4)]
    if name == "turn":
        turn = 45.0 * st.turn_dir
        return [
            Step("R" if k % 2 == 0 else "L", (-w if k % 2 == 0 else w, 0), arc=arc, turn=turn,
                 weight=0.3 if k % 2 == 0 else 0.7, bounce=0.5)
            for k in range(8)
        ]  # fmt: skip
    raise ValueError(f"unknown leg move {name!r}")


def mirror_move(steps: list[Step]) -> list[Step]:
    """Left-right mirror of a leg move."""
    out = []
    for st in steps:
        if st.foot == "B":
            out.append(Step("B", (-st.to_r[0], st.to_r[1]), st.air, st.arc, 1.0 - st.weight, st.bounce, -st.turn,
                            (-st.to[0], st.to[1])))  # fmt: skip
        else:
            out.append(Step({"L": "R", "R": "L", None: None}[st.foot], (-st.to[0], st.to[1]), st.air, st.arc,
                            1.0 - st.weight, st.bounce, -st.turn))  # fmt: skip
    return out


# ----------------------------------------------------------------------------------------------
# Style


@dataclass
class DanceStyle:
    """Per-song dance style (metres, degrees, unitless factors)."""

    stance: float = 0.13  # half distance between the ankles in the home stance
    step_c: float = 0.18  # step-touch half travel
    side_step: float = 0.22  # grapevine step
    arc: float = 0.07  # foot lift while stepping
    knee_lift: float = 0.24  # foot height of a knee lift
    bounce: float = 0.035  # pelvis dip on the beat
    stand: float = 0.035  # how far below a straight-leg height the pelvis stands
    ease: float = 0.7  # 0 = even speed, 1 = full stop on every beat
    arm_amp: float = 1.0
    elbow: float = 0.0
    lean: float = 3.0  # forward lean of the pelvis, degrees
    turn_out: float = 8.0  # feet turned out, degrees
    turn_dir: float = 1.0
    noise: float = 2.0  # degrees of slow upper-body drift
    moves: dict[str, list[tuple[str, str, bool]]] = field(default_factory=dict)


def draw_style(rng: np.random.Generator, plan: SongPlan) -> DanceStyle:
    """A random style, with moves per section: each section type gets 2 (leg move, arm pattern,
    mirrored) phrases that alternate; fast songs get fewer travelling steps."""
    fast = plan.tempo > 135
    st = DanceStyle(
        stance=float(rng.uniform(0.11, 0.16)),
        step_c=float(rng.uniform(0.14, 0.2 if fast else 0.24)),
        side_step=float(rng.uniform(0.16, 0.2 if fast else 0.26)),
        arc=float(rng.uniform(0.05, 0.09)),
        knee_lift=float(rng.uniform(0.18, 0.28 if fast else 0.32)),
        bounce=float(rng.uniform(0.02, 0.05)),
        stand=float(rng.uniform(0.025, 0.05)),
        ease=float(rng.uniform(0.55, 0.85)),
        arm_amp=float(rng.uniform(0.7, 1.2)),
        elbow=float(rng.uniform(-8, 12)),
        lean=float(rng.uniform(1.0, 6.0)),
        turn_out=float(rng.uniform(4.0, 14.0)),
        turn_dir=float(rng.choice([-1.0, 1.0])),
        noise=float(rng.uniform(1.0, 3.0)),
    )
    legs_pool = ["bounce", "sway", "step_touch", "knee_lift", "kick", "march", "grapevine", "jack"]
    for name in ("intro", "verse", "chorus", "bridge", "outro"):
        picks = rng.choice(len(legs_pool), size=2, replace=False)
        arms = rng.choice(len(ARM_PATTERNS), size=2, replace=False)
        st.moves[name] = [
            (legs_pool[int(p)], ARM_PATTERNS[int(a)], bool(rng.random() < 0.5)) for p, a in zip(picks, arms)
        ]
    return st


# ----------------------------------------------------------------------------------------------
# Core: timeline -> poses


def _ease(u: np.ndarray, s: float) -> np.ndarray:
    """Beat easing: ``s`` = 0 moves at even speed, ``s`` = 1 stops on the beat (quintic
    smootherstep, whose speed 30 u^2 (1-u)^2 concentrates each stroke between the beats)."""
    return (1.0 - s) * u + s * _smooth(u)


def _smooth(u: np.ndarray) -> np.ndarray:
    return u * u * u * (u * (6 * u - 15) + 10)


def _unwrap_aa(keys: np.ndarray) -> np.ndarray:
    """Along axis 0, replace each axis-angle by its equivalent (angle - 2 pi) form when that is
    closer to the previous key, so interpolation never takes the long way round."""
    out = keys.copy()
    for k in range(1, len(out)):
        a = out[k]
        ang = np.linalg.norm(a, axis=-1, keepdims=True)
        alt = a * (1.0 - 2 * math.pi / np.maximum(ang, 1e-9))
        better = np.linalg.norm(alt - out[k - 1], axis=-1) < np.linalg.norm(a - out[k - 1], axis=-1)
        out[k] = np.where(better[..., None], alt, a)
    return out


def _catmull_rom(keys: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Uniform Catmull-Rom spline through ``keys`` (K, ...) at continuous key positions ``p`` (T,)."""
    k = len(keys)
    j = np.clip(np.floor(p).astype(np.int64), 0, k - 1)
    tau = np.clip(p - j, 0.0, 1.0)
    sl = [1] * (keys.ndim - 1)
    tau = tau.reshape(-1, *sl)
    p0, p1 = keys[np.clip(j - 1, 0, k - 1)], keys[j]
    p2, p3 = keys[np.clip(j + 1, 0, k - 1)], keys[np.clip(j + 2, 0, k - 1)]
    return 0.5 * (
        2 * p1
        + (p2 - p0) * tau
        + (2 * p0 - 5 * p1 + 4 * p2 - p3) * tau**2
        + (3 * p1 - p0 - 3 * p2 + p3) * tau**3
    )


def _slerp_aa(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per-frame slerp between axis-angle rotations (T, J, 3) with weights (T,)."""
    qa = axis_angle_to_quaternion(torch.as_tensor(a))
    qb = axis_angle_to_quaternion(torch.as_tensor(b))
    t = torch.as_tensor(w, dtype=qa.dtype).reshape(-1, 1, 1).expand(*qa.shape[:-1], 1)
    return quaternion_to_axis_angle(quaternion_slerp(qa, qb, t)).numpy()


def _knee_table() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hip-to-ankle distance as a function of knee flexion, per leg: (angles, dist_L, dist_R)."""
    ang = np.linspace(0.0, math.radians(150), 3001)
    out = []
    for knee, ankle in ((L_KNEE, L_ANKLE), (R_KNEE, R_ANKLE)):
        v = _OFF[knee][None] + np.einsum("tij,j->ti", _rx_batch(ang), _OFF[ankle])
        out.append(np.linalg.norm(v, axis=-1))
    return ang, out[0], out[1]


_KNEE_ANG, _KNEE_DL, _KNEE_DR = _knee_table()


def solve_leg(
    side: str, pelvis_pos: np.ndarray, pelvis_rot: np.ndarray, ankle_target: np.ndarray,
    foot_rot: np.ndarray, knee_out: float = 0.08,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Analytic two-bone IK of one leg on the exact skeleton offsets.

    Args:
        side: "L" or "R".
        pelvis_pos: (T, 3) pelvis world positions; pelvis_rot: (T, 3, 3) its world rotation.
        ankle_target: (T, 3) wanted ankle world positions.
        foot_rot: (T, 3, 3) wanted world rotation of the ankle (the foot's orientation).
        knee_out: how far (radians) the knee points outward of the foot direction.

    Returns local rotation matrices (hip, knee, ankle), each (T, 3, 3). Targets out of reach
    leave the leg straight toward the target.
    """
    hip, knee, ankle = (L_HIP, L_KNEE, L_ANKLE) if side == "L" else (R_HIP, R_KNEE, R_ANKLE)
    table = _KNEE_DL if side == "L" else _KNEE_DR
    h = pelvis_pos + np.einsum("tij,j->ti", pelvis_rot, _OFF[hip])
    v = ankle_target - h
    d = np.linalg.norm(v, axis=-1)
    d = np.clip(d, table[-1] + 1e-6, table[0] - 1e-6)
    theta = np.interp(-d, -table, _KNEE_ANG)  # table decreases with the angle
    r_knee = _rx_batch(theta)
    u = _OFF[knee][None] + np.einsum("tij,j->ti", r_knee, _OFF[ankle])  # hip frame, rest hip
    t_loc = np.einsum("tji,tj->ti", pelvis_rot, v)  # target direction in the pelvis frame
    # The knee's flexion axis should be the foot's lateral axis (knee over the toes), turned out.
    lat_world = foot_rot[..., :, 0]
    sign = 1.0 if side == "L" else -1.0
    fwd_world = foot_rot[..., :, 2]
    lat_world = math.cos(knee_out) * lat_world - sign * math.sin(knee_out) * fwd_world
    foot_lat = np.einsum("tji,tj->ti", pelvis_rot, lat_world)
    x = np.array([1.0, 0.0, 0.0])
    f_rest = _frame(u, np.broadcast_to(x, u.shape))
    f_tgt = _frame(t_loc, foot_lat)
    r_hip = f_tgt @ np.swapaxes(f_rest, -1, -2)
    glob_knee = pelvis_rot @ r_hip @ r_knee
    r_ankle = np.swapaxes(glob_knee, -1, -2) @ foot_rot
    return r_hip, r_knee, r_ankle


@dataclass
class DanceResult:
    """Output of :func:`choreograph`.

    Attributes:
        poses: (T, 72) axis-angle, joint 0 = global orientation; trans: (T, 3) pelvis, metres.
        t0: audio time of frame 0 (the first lyric line's start), seconds.
        planted: (T, 2) bool, left/right foot planted (stationary on the floor) by construction.
        gesture: (T,) per frame the gesture being performed (index into KEYWORDS) or -1.
        bar_moves: per bar (from the song's bar 0) the (leg move, arm pattern) danced, or None
            before the motion starts.
    """

    poses: np.ndarray
    trans: np.ndarray
    t0: float
    planted: np.ndarray
    gesture: np.ndarray
    bar_moves: list


def choreograph(
    plan: SongPlan, lines: list[SynthLine], rng: np.random.Generator, style: DanceStyle | None = None,
    fps: int = FPS,
) -> DanceResult:  # fmt: skip
    """Dance to ``plan`` from the first lyric line to the end of the last bar.

    Raises ValueError when there are no lyric lines (frame 0 is the first line's start).
    """
    if not lines:
        raise ValueError("choreograph needs at least one lyric line: frame 0 is the first line's start")
    st = style if style is not None else draw_style(rng, plan)
    spb = plan.seconds_per_beat
    t0 = float(lines[0].start)
    t_end = plan.music_end
    num_frames = int(round((t_end - t0) * fps))
    times = t0 + np.arange(num_frames) / fps
    phi = (times - plan.lead_in) / spb  # beats since beat 0
    beat_idx = np.floor(phi + 1e-9).astype(np.int64)
    frac = np.clip(phi - beat_idx, 0.0, 1.0)
    phi_w = beat_idx + _ease(frac, st.ease)
    nb = plan.num_beats

    # ---- per-bar choreography
    bar_of_section = {}
    for sec in plan.sections:
        for b in range(sec.num_bars):
            bar_of_section[sec.start_bar + b] = (sec, b)
    first_bar = int(round((t0 - plan.lead_in) / plan.seconds_per_bar))
    keyword_bars = set()
    for ln in lines:
        if ln.gesture is not None:
            keyword_bars.update(range(ln.bar, ln.bar + ln.num_bars))
    bar_moves: list = [None] * plan.num_bars
    steps: list[Step] = [Step() for _ in range(nb + 1)]
    arm_keys: list[UpperPose | None] = [None] * (2 * nb + 3)
    turn_here = False
    # The dancer wanders about the stage: a phrase whose move steps with both feet early on may
    # start from a new spot (its first steps travel there). Home offsets per beat, metres (x, z).
    home_off = np.zeros((nb + 1, 2))
    spot = np.zeros(2)
    for bar in range(first_bar, plan.num_bars):
        sec, b = bar_of_section[bar]
        phrase = b // 2
        leg, arms, mirrored = st.moves[sec.name][phrase % len(st.moves[sec.name])]
        if phrase % 2 == 1:
            mirrored = not mirrored
        pair = {bar - (b % 2), bar - (b % 2) + 1}
        short = b == sec.num_bars - 1 and b % 2 == 0  # a lone last bar: close in 4 beats
        if b % 2 == 0:
            # A stepping turn now and then, only on 2 bars free of gesture lines (gestures are
            # performed facing the camera).
            turn_here = (
                not short
                and not (pair & keyword_bars)
                and bar + 1 < plan.num_bars
                and rng.random() < (0.6 if sec.name in ("bridge", "outro") else 0.25)
            )
        if turn_here:
            leg = "turn"
        move = leg_move(leg, st)
        if short and leg in ("grapevine", "turn", "step_touch"):
            move = leg_move("bounce", st)
        if mirrored:
            move = mirror_move(move)
        if b % 2 == 0 and leg in ("step_touch", "march", "grapevine", "knee_lift", "kick", "jack", "turn"):
            # Alternate between the front and the back of the stage, anywhere across it: the
            # feet then cover both floor directions, which levelling a tilted camera needs.
            front = spot[1] <= 0.0
            spot = np.array([np.clip(spot[0] + rng.uniform(-0.25, 0.25), -0.3, 0.3),
                             (1.0 if front else -1.0) * rng.uniform(0.15, 0.22)])  # fmt: skip
        half = (b % 2) * 4
        for k in range(4):
            steps[bar * 4 + k + 1] = move[half + k]
            home_off[bar * 4 + k + 1] = spot
        bar_moves[bar] = (leg, arms)
        keys, per_beat = arm_pattern(arms, st.arm_amp, st.elbow)
        if mirrored:
            keys = [mirror_pose(k) for k in keys]
        for hk in range(8):
            j = bar * 8 + hk
            if per_beat == 2:
                arm_keys[j] = keys[(hk + b * 8) % len(keys)]
            elif hk % 2 == 0:
                arm_keys[j] = keys[(hk // 2 + b * 4) % len(keys)]
    # ---- feet and pelvis key states per beat
    start_beat = first_bar * 4
    home_l, home_r = np.array([st.stance, 0.0]), np.array([-st.stance, 0.0])
    pos = {"L": np.zeros((nb + 1, 2)), "R": np.zeros((nb + 1, 2))}
    air = {"L": np.zeros(nb + 1), "R": np.zeros(nb + 1)}
    arc = {"L": np.zeros(nb + 1), "R": np.zeros(nb + 1)}
    yaw = {"L": np.zeros(nb + 1), "R": np.zeros(nb + 1)}
    weight = np.full(nb + 1, 0.5)
    bounce = np.ones(nb + 1)
    heading = np.zeros(nb + 1)
    flight = np.zeros(nb + 1)  # jump height of the interval ending on each beat
    cur = {"L": home_l.copy(), "R": home_r.copy()}
    cur_yaw = {"L": math.radians(st.turn_out), "R": -math.radians(st.turn_out)}
    psi = 0.0
    for k in range(nb + 1):
        s = steps[k] if k > start_beat else Step()
        psi_new = psi + math.radians(s.turn)
        flight[k] = 0.0
        if s.foot == "B":
            for f, target in (("L", s.to), ("R", s.to_r)):
                cur[f] = np.array(target, dtype=np.float64) + home_off[k]
                arc[f][k] = s.arc
            flight[k] = s.arc
        elif s.foot is not None:
            to = np.array(s.to, dtype=np.float64) + home_off[k]
            if s.turn != 0.0:
                # Stepping turn: the foot lands at its home spot around the turned heading and
                # points half a step ahead, so the hip twists by at most half a step while planted.
                home = home_l if s.foot == "L" else home_r
                c, sn = math.cos(psi_new), math.sin(psi_new)
                to = np.array([c * home[0] + sn * home[1], -sn * home[0] + c * home[1]]) + home_off[k]
                out = math.radians(st.turn_out) * (1 if s.foot == "L" else -1)
                cur_yaw[s.foot] = psi_new + math.radians(s.turn) / 2 + out
            elif abs(psi % (2 * math.pi)) < 1e-6 or abs(psi % (2 * math.pi) - 2 * math.pi) < 1e-6:
                cur_yaw[s.foot] = math.radians(st.turn_out) * (1 if s.foot == "L" else -1) + psi
            cur[s.foot] = to
            air[s.foot][k] = s.air
            arc[s.foot][k] = s.arc
        for f in ("L", "R"):
            pos[f][k] = cur[f]
            yaw[f][k] = cur_yaw[f]
        weight[k] = s.weight
        bounce[k] = s.bounce
        heading[k] = psi_new
        psi = psi_new
    # ---- per-frame feet
    k0 = np.clip(beat_idx, 0, nb - 1)
    k1 = k0 + 1
    e_feet = _smooth(frac)
    ankle_t = {}
    foot_rot = {}
    planted = np.zeros((num_frames, 2), dtype=bool)
    for i, f in enumerate(("L", "R")):
        p0, p1 = pos[f][k0], pos[f][k1]
        xz = p0 + (p1 - p0) * e_feet[:, None]
        h0, h1 = air[f][k0], air[f][k1]
        moving = np.linalg.norm(p1 - p0, axis=-1) > 1e-9
        lift = (
            h0
            + (h1 - h0) * e_feet
            + np.where(moving & (h1 == 0) & (h0 == 0), arc[f][k1], 0.0) * np.sin(math.pi * e_feet)
        )
        # Lifted feet point the toes down a little; planted feet are flat.
        y = ANKLE_HEIGHT + lift
        ankle_t[f] = np.stack([xz[:, 0], y, xz[:, 1]], -1)
        yw = yaw[f][k0] + (yaw[f][k1] - yaw[f][k0]) * e_feet
        pitch = np.clip(lift / 0.25, 0, 1) * math.radians(25)
        foot_rot[f] = _ry_batch(yw) @ _rx_batch(pitch)
        planted[:, i] = (~moving) & (h0 == 0) & (h1 == 0) & (np.abs(yaw[f][k1] - yaw[f][k0]) < 1e-12)
    gest_aa, gest_w, gesture_label, hip_flex = _gesture_track(
        lines, plan, times, phi_w, t0, fps, rng, st.arm_amp
    )
    # ---- pelvis
    w = weight[k0] + (weight[k1] - weight[k0]) * e_feet
    mid = 0.5 * (ankle_t["L"][:, [0, 2]] + ankle_t["R"][:, [0, 2]])
    span = ankle_t["L"][:, [0, 2]] - ankle_t["R"][:, [0, 2]]
    pel_xz = mid + span * (w[:, None] - 0.5) * 0.75
    psi_f = heading[k0] + (heading[k1] - heading[k0]) * e_feet
    sway = (w - 0.5) * 2.0  # -1 on the right foot .. +1 on the left foot
    pel_yaw = psi_f + math.radians(4.0) * sway * st.arm_amp
    pel_roll = -math.radians(3.5) * sway
    pel_pitch = math.radians(st.lean)
    pel_rot = _ry_batch(pel_yaw) @ _rx_batch(pel_pitch + hip_flex) @ _rz_batch(pel_roll)
    # Knees dip on every beat: bottom exactly on the beat.
    dip_depth = st.bounce * (bounce[k0] + (bounce[k1] - bounce[k0]) * frac)
    dip = dip_depth * 0.5 * (1.0 + np.cos(2 * math.pi * phi_w))
    straight = ANKLE_HEIGHT + 0.88
    # Jumps: the body flies as high as the feet lift (feet and pelvis leave and land together).
    want_y = straight - st.stand - dip + flight[k1] * np.sin(math.pi * e_feet)
    # Reach limit: each hip must stay within reach of its ankle target.
    limit = np.full(num_frames, np.inf)
    for f, hip, table in (("L", L_HIP, _KNEE_DL), ("R", R_HIP, _KNEE_DR)):
        hoff = np.einsum("tij,j->ti", pel_rot, _OFF[hip])
        horiz = np.linalg.norm(np.stack([pel_xz[:, 0] + hoff[:, 0], pel_xz[:, 1] + hoff[:, 2]], -1)
                               - ankle_t[f][:, [0, 2]], axis=-1)  # fmt: skip
        reach = table[0] * 0.985
        vert = np.sqrt(np.maximum(reach**2 - horiz**2, 0.0))
        limit = np.minimum(limit, ankle_t[f][:, 1] + vert - hoff[:, 1])
    k_soft = 0.015
    pel_y = -k_soft * np.logaddexp(-want_y / k_soft, -limit / k_soft)
    pelvis = np.stack([pel_xz[:, 0], pel_y, pel_xz[:, 1]], -1)

    # ---- legs by IK
    rots = np.tile(np.eye(3), (num_frames, NUM_JOINTS, 1, 1))
    rots[:, PELVIS] = pel_rot
    for f, (hip, knee, ankle) in (("L", (L_HIP, L_KNEE, L_ANKLE)), ("R", (R_HIP, R_KNEE, R_ANKLE))):
        r_hip, r_knee, r_ankle = solve_leg(f, pelvis, pel_rot, ankle_t[f], foot_rot[f])
        rots[:, hip], rots[:, knee], rots[:, ankle] = r_hip, r_knee, r_ankle

    # ---- upper body: base pattern track
    upper = _catmull_rom(_fill_keys(arm_keys), 2.0 * phi_w)  # (T, 24, 3)

    upper = _slerp_aa(upper, gest_aa, gest_w)

    # Slow "breathing" drift on the upper body (smooth noise, a few degrees).
    drift = _smooth_noise(rng, num_frames, (len(UPPER_JOINTS), 3), st.noise, fps)
    up_m = _to_mat(upper[:, list(UPPER_JOINTS)]) @ _to_mat(drift)
    rots[:, list(UPPER_JOINTS)] = up_m
    # The spine counters most of the pelvis's sway so the chest faces the heading.
    counter = (
        _rz_batch(-pel_roll * 0.8)
        @ _ry_batch(-(pel_yaw - psi_f) * 0.7)
        @ _rx_batch(np.full(num_frames, -pel_pitch * 0.6))
    )
    rots[:, SPINE1] = counter @ rots[:, SPINE1]

    poses = _to_aa(rots).reshape(num_frames, NUM_JOINTS * 3)
    return DanceResult(
        poses=poses, trans=pelvis, t0=t0, planted=planted, gesture=gesture_label, bar_moves=bar_moves
    )


def _gesture_track(
    lines: list[SynthLine], plan: SongPlan, times: np.ndarray, phi_w: np.ndarray, t0: float, fps: int,
    rng: np.random.Generator, amp: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Per keyword line a key track of its gesture, blended in and out around the line's
    boundaries (``BLEND_FRAMES`` frames centred on each). Returns (gesture pose (T, 24, 3)
    axis-angle, its weight (T,), the gesture index per frame inside lines (T,) or -1, the extra
    hip flexion (T,) radians of the "down" gesture)."""
    from .lyrics import KEYWORDS

    num_frames = len(times)
    spb = plan.seconds_per_beat
    gest_aa = np.zeros((num_frames, NUM_JOINTS, 3))
    hip_flex = np.zeros(num_frames)
    gest_w = np.zeros(num_frames)
    gesture_label = np.full(num_frames, -1, dtype=np.int64)
    for ln in lines:
        if ln.gesture is None:
            continue
        jitter = rng.uniform(-1, 1, size=6)
        keys = gesture_keys(ln.gesture, jitter, amp)
        # One key per beat: every stroke of the gesture starts and ends on a beat.
        start_key = int(round((ln.start - plan.lead_in) / spb))
        end_key = int(round((ln.end - plan.lead_in) / spb))
        n = end_key - start_key
        track = np.stack([_to_aa(upper_pose_matrices(keys[q % len(keys)])) for q in range(len(keys))])
        idx = np.arange(-2, n + 3)
        track = _unwrap_aa(track[np.clip(idx, 0, None) % len(keys)])
        f_lo = max(0, int(math.floor((ln.start - t0) * fps)) - BLEND_FRAMES)
        f_hi = min(num_frames, int(math.ceil((ln.end - t0) * fps)) + BLEND_FRAMES)
        if f_hi <= f_lo:
            continue
        fr = np.arange(f_lo, f_hi)
        pk = np.clip(phi_w[fr] - start_key, -2.0, n + 2.0) + 2.0
        g = _catmull_rom(track, pk)
        tf = times[fr]
        half = BLEND_FRAMES / (2.0 * fps)
        wi = np.clip((tf - (ln.start - half)) / (2 * half), 0, 1) * np.clip(
            ((ln.end + half) - tf) / (2 * half), 0, 1
        )
        wi = _smooth(wi)
        prev = gest_w[fr]
        fresh = prev <= 1e-9
        mix = np.where(fresh, 1.0, wi / np.maximum(prev + wi, 1e-9))
        gest_aa[fr] = np.where(fresh[:, None, None], g, _slerp_aa(gest_aa[fr], g, mix))
        gest_w[fr] = np.minimum(1.0, prev + wi)
        if ln.gesture == "down":
            hip_flex[fr] += wi * math.radians(HIP_FLEX_DOWN)
        inside = (tf >= ln.start - 1e-9) & (tf < ln.end - 1e-9)
        gesture_label[fr[inside]] = KEYWORDS.index(ln.gesture)
    return gest_aa, gest_w, gesture_label, hip_flex


def _fill_keys(keys: list[UpperPose | None]) -> np.ndarray:
    """Axis-angle key array (K, 24, 3) from key poses on the half-beat grid. Beat-grid patterns
    leave odd keys empty: those get the Catmull-Rom midpoint of their neighbours (so the spline
    is the pattern's own beat-grid spline); keys before the first / after the last are held."""
    filled = [k for k, p in enumerate(keys) if p is not None]
    out = np.zeros((len(keys), NUM_JOINTS, 3))
    if not filled:
        out[:] = _to_aa(upper_pose_matrices(UpperPose(REST_L, REST_R)))
        return out
    vals = _unwrap_aa(np.stack([_to_aa(upper_pose_matrices(keys[k])) for k in filled]))
    out[filled] = vals
    pos = np.searchsorted(filled, np.arange(len(keys)))
    for k in range(len(keys)):
        if keys[k] is not None:
            continue
        i = int(pos[k])  # filled[i - 1] < k < filled[i]
        if i == 0:
            out[k] = vals[0]
        elif i >= len(filled):
            out[k] = vals[-1]
        else:
            p0, p1 = vals[max(i - 2, 0)], vals[i - 1]
            p2, p3 = vals[i], vals[min(i + 1, len(vals) - 1)]
            out[k] = (-p0 + 9 * p1 + 9 * p2 - p3) / 16.0
    return out


def _smooth_noise(
    rng: np.random.Generator, n: int, shape: tuple[int, ...], deg: float, fps: int
) -> np.ndarray:
    """Smooth random rotations (n, *shape) axis-angle of about ``deg`` degrees, ~1 s correlation."""
    from scipy.ndimage import gaussian_filter1d

    raw = rng.standard_normal((n + 2 * fps, *shape))
    sm = gaussian_filter1d(raw, sigma=fps * 0.4, axis=0)[fps : fps + n]
    sm /= max(float(sm.std()), 1e-9)
    return sm * math.radians(deg) * 0.5


__all__ = [
    "ARM_PATTERNS", "BLEND_FRAMES", "LEG_MOVES", "Arm", "DanceResult", "DanceStyle", "Step", "UpperPose",
    "arm_pattern", "choreograph", "draw_style", "gesture_keys", "leg_move", "mirror_move", "mirror_pose",
    "reach", "solve_leg", "upper_pose_matrices",
]  # fmt: skip
