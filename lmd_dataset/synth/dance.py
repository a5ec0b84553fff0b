"""LMD-Synth dance: SMPL motion (30 fps, y-up, ground at y = 0) that dances to a planned song.

How it is built (all times on the song's beat grid, ``SongPlan.beat_phase``: exact for MIDI
songs, estimated and not uniform for recordings; see ``justlmd.lmd_dataset.synth.music``):

* **Timing.** Every frame has a beat phase ``phi`` (beats since beat 0). The whole body moves on a
  *warped* phase ``phi_w = floor(phi) + e(frac(phi))`` where ``e`` eases in and out of each beat
  (a per-song mix of linear and smootherstep): all joints slow down on the beat and move fastest
  between beats, so the local minima of joint speed (the "motion beats") fall on the music's beats.
  Above ``HALF_TIME_BPM`` (125) the groove goes to half time: the warp, the arm keys and the
  steps run over pairs of beats (a "tick" of 2 beats), so the motion beats are every other beat
  and stay far enough apart to survive the σ = 5 frames smoothing of the beat metrics; the
  knees still bend on every beat.
* **Legs.** A repertoire of 8-step moves (bounce, sway, step-touch, knee lifts, kicks, march in
  place, grapevine-ish side steps, small jumping jacks, a slow 4-bar stepping turn up to 120
  BPM) gives, for every tick, where each foot is planted (or held in the air), how the weight
  is shared and how deep the knees dip. Feet travel between ticks on an eased arc (also when
  stepping in place) and land on the beat; a planted foot does not move at all; both feet leave
  the floor only in jumps (airborne mid-tick, landing before the beat). The pelvis follows the
  weight and dips on every beat (knee bends whose bottoms are on the beats). Analytic two-bone
  IK on the exact skeleton offsets solves hip and knee so each ankle sits exactly on its target
  (the pelvis is lowered where a target would be out of reach), and the ankle keeps the foot
  flat and pointing where it was planted, so planted feet do not slide. Every 2-bar phrase of a
  stepping move the dancer may travel to another spot of the stage (alternately front and
  back), which also gives the floor fit of a tilted camera something to fit.
* **Energy.** The loudness per beat (``SongPlan.energy_at_beats`` for recordings; for MIDI songs,
  which have none, the section's level: choruses loud, intro/outro soft) scales the knee dips,
  the step sizes and lifts, and the arms' excursion from rest (x0.45 when silent, x1.0 at 0.7,
  up to x1.25 at full loudness; lifts stay capped below the gesture detectors' thresholds).
* **Upper body.** Arm patterns (swings, pumps, side sways, elbow grooves, hands on hips,
  shimmies), drawn per section so the styling changes with the sections, and spine/head grooves
  are key poses on the beats (every other beat in half time), interpolated by Catmull-Rom
  splines in the warped phase.
* **Gestures.** During a lyric line with a gesture keyword the dancer performs that gesture
  (:func:`gesture_keys`) for the line's whole duration, blended in over the beat (tick) before
  the line and out over its last one, in the warped phase, so the blends too are still on the
  beats. Arm gestures leave the legs dancing (no base turns under gesture lines). Whole-body
  gestures (``BODY_GESTURES``) take over the legs for the line's ticks: "jump" jumps with both
  feet (``JUMP_HEIGHT``) on every tick (every other beat above 120 BPM); "turn" steps a quarter
  turn per tick (full spins, ending facing front); "step" marches with high knees
  (``HIGH_KNEE``) while travelling to the other half of the stage; "drop" squats
  (``SQUAT_DEPTH``); "back" steps back and leans back (``BACK_LEAN_DEG``); "shake" twists the
  chest against the hips at ~6 Hz (``SHIMMY_DEG``); "stop" freezes the legs (small knee pulses
  only). "down" also tips the pelvis forward.
* **Variation.** Each song draws a style: stance, step sizes, bounce depth, arm amplitude and
  elbow bend, the easing sharpness, lean, the moves and arm patterns per section (repeated
  sections repeat their choreography), gesture pose jitter, and slow "breathing" noise.

Joint angles stay in human ranges (knee 0-130 deg of flexion, hip below 120 deg, elbow 0-150
deg). Arms are posed in the chest's frame (x left, y up, z forward) by direction (:class:`Arm`)
or by where the wrist should be (:func:`reach`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import numpy as np
import torch

from ..core.rotations import (
    axis_angle_to_matrix,
    axis_angle_to_quaternion,
    euler_to_matrix,
    matrix_to_axis_angle,
    quaternion_slerp,
    quaternion_to_axis_angle,
)
from ..core.skeleton import FPS, NUM_JOINTS, REST_OFFSETS
from .lyrics import SynthLine
from .music import SongPlan

HIP_FLEX_DOWN = 35.0  # degrees the pelvis tips forward for "down" (the spine bends the rest)
BACK_LEAN_DEG = 20.0  # degrees the spine leans back for "back"
BODY_GESTURES = ("jump", "turn", "drop", "step", "shake", "stop", "back")  # legs/root change too
SQUAT_DEPTH = 0.27  # metres the pelvis sinks for "drop"
JUMP_HEIGHT = 0.13  # metres both feet leave the floor for "jump" (base-dance hops stay <= 0.04)
HIGH_KNEE = 0.26  # metres the stepping foot's ankle rises for "step" (base-dance lifts <= 0.14)
SHIMMY_DEG = 9.0  # chest twist amplitude of "shake", degrees (the pelvis counters 40 %)
ANKLE_HEIGHT = 0.085  # ankle joint above the floor with the foot flat (toe joint ~2.5 cm up)

# Joint indices
PELVIS, L_HIP, R_HIP, SPINE1, L_KNEE, R_KNEE, SPINE2, L_ANKLE, R_ANKLE, SPINE3 = range(10)
L_FOOT, R_FOOT, NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER = range(10, 18)
L_ELBOW, R_ELBOW, L_WRIST, R_WRIST, L_HAND, R_HAND = range(18, 24)
UPPER_JOINTS = (SPINE1, SPINE2, SPINE3, NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER,
                L_ELBOW, R_ELBOW, L_WRIST, R_WRIST, L_HAND, R_HAND)  # fmt: skip

_OFF = REST_OFFSETS


# ----------------------------------------------------------------------------------------------
# Small rotation helpers (numpy in and out); all go through justlmd.lmd_dataset.core.rotations.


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
    keys = _GESTURE_KEYS.get(gesture)
    if keys is None:
        raise ValueError(f"unknown gesture {gesture!r}")
    return keys(j, amp, down_arm_l, down_arm_r)


# One function per keyword gesture: its key poses from the jitter ``j`` (6,), the rhythm's
# amplitude ``amp``, and the relaxed arms hanging down (for the one-handed gestures).
def _keys_up(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    sx, sz = 0.30 + 0.05 * j[0], 0.05 + 0.04 * j[1]
    hi = UpperPose(reach("L", (sx, 0.50, sz), (1, 0, 0)), reach("R", (-sx, 0.50, sz), (-1, 0, 0)),
                   spine=(-5, 0, 0), neck=(-14 + 4 * j[3], 0, 0), collars=16)  # fmt: skip
    lo_y = 0.50 - 0.10 * amp
    lo = UpperPose(reach("L", (sx - 0.02, lo_y, sz + 0.03), (1, 0, 0)), reach("R", (-sx + 0.02, lo_y, sz + 0.03), (-1, 0, 0)),
                   spine=(-3, 0, 0), neck=(-10 + 4 * j[3], 0, 0), collars=12)  # fmt: skip
    return [hi, lo]


def _keys_down(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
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


def _keys_clap(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    y, z = -0.12 + 0.04 * j[0], 0.36 + 0.03 * j[1]
    hint = (1, -1, 0)
    closed = UpperPose(reach("L", (0.025, y, z), hint), reach("R", (-0.025, y, z), (-1, -1, 0)),
                       spine=(6, 0, 0), neck=(6, 0, 0))  # fmt: skip
    w = 0.15 + 0.03 * amp
    open_ = UpperPose(reach("L", (w, y + 0.03, z - 0.04), hint), reach("R", (-w, y + 0.03, z - 0.04), (-1, -1, 0)),
                      spine=(2, 0, 0), neck=(0, 0, 0))  # fmt: skip
    return [closed, open_]


def _keys_wave(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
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


def _keys_point(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    x, y = -0.12 - 0.04 * j[0], 0.02 + 0.04 * j[1]
    hint = (-1, -1, 0)
    k0 = UpperPose(down_arm_l, reach("R", (x, y, 0.52), hint), spine=(2, 0, -8 - 3 * j[2]), neck=(0, 0, 6))
    k1 = UpperPose(
        down_arm_l,
        reach("R", (x, y + 0.07 * amp, 0.50), hint),
        spine=(2, 0, -6 - 3 * j[2]),
        neck=(-4, 0, 6),
    )
    return [k0, k1]


def _keys_no(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    # Forearms crossed in an X in front of the chest (left in front), head shaking.
    y = -0.12 + 0.03 * j[0]
    l_arm = reach("L", (-0.17, y, 0.30), (1, -0.6, 0))
    r_arm = reach("R", (0.17, y + 0.04, 0.22), (-1, -0.6, 0))
    k0 = UpperPose(l_arm, r_arm, spine=(4, 0, 0), neck=(2, 0, 22 + 5 * j[2]))
    k1 = UpperPose(l_arm, r_arm, spine=(4, 0, 0), neck=(2, 0, -22 - 5 * j[2]))
    return [k0, k1]


def _keys_fly(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    y = 0.02 + 0.04 * j[0]
    f = 0.10 * amp
    hi = UpperPose(reach("L", (0.69, y + f, 0.03 * j[1]), (0, 1, 0), -12), reach("R", (-0.69, y + f, 0.03 * j[1]), (0, 1, 0), -12),
                   spine=(-3, 0, 0), neck=(-6, 0, 0), collars=8)  # fmt: skip
    lo = UpperPose(reach("L", (0.68, y - f, 0.03 * j[1]), (0, 1, 0), 12), reach("R", (-0.68, y - f, 0.03 * j[1]), (0, 1, 0), 12),
                   spine=(2, 0, 0), neck=(0, 0, 0), collars=0)  # fmt: skip
    return [hi, lo]


def _keys_left(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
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


def _keys_right(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    return [mirror_pose(k) for k in gesture_keys("left", j * np.array([1, 1, 1, 1, 1, 1]), amp)]


def _keys_jump(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    # Fists pumping at the sides: elbows bent, forearms forward, up on one beat, down on the next.
    hint = (1, -0.3, -0.3)
    lo = UpperPose(reach("L", (0.24 + 0.02 * j[0], -0.36, 0.22), hint), reach("R", (-0.24 - 0.02 * j[0], -0.36, 0.22), (-1, -0.3, -0.3)),
                   spine=(4, 0, 0), neck=(6, 0, 0), collars=-2)  # fmt: skip
    hi = UpperPose(reach("L", (0.25, -0.22 + 0.04 * amp, 0.24), hint), reach("R", (-0.25, -0.22 + 0.04 * amp, 0.24), (-1, -0.3, -0.3)),
                   spine=(-2, 0, 0), neck=(-4, 0, 0), collars=8)  # fmt: skip
    return [lo, hi]


def _keys_turn(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    # Arms held low and a little out while the body spins.
    y = -0.42 + 0.03 * j[0]
    k0 = UpperPose(reach("L", (0.33, y, 0.12), (1, 0, -0.3)), reach("R", (-0.33, y, 0.12), (-1, 0, -0.3)),
                   spine=(2, 0, 0), neck=(4, 0, 0))  # fmt: skip
    k1 = UpperPose(reach("L", (0.35, y + 0.04 * amp, 0.10), (1, 0, -0.3)), reach("R", (-0.35, y + 0.04 * amp, 0.10), (-1, 0, -0.3)),
                   spine=(0, 0, 0), neck=(0, 0, 0), collars=4)  # fmt: skip
    return [k0, k1]


def _keys_drop(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    # Hands on the knees of the squatting legs (the legs code lowers the pelvis).
    y = -0.40 + 0.02 * j[0]
    k0 = UpperPose(reach("L", (0.17, y, 0.30), (1, 0, -0.4)), reach("R", (-0.17, y, 0.30), (-1, 0, -0.4)),
                   spine=(6, 0, 0), neck=(-8, 0, 0))  # fmt: skip
    k1 = UpperPose(reach("L", (0.18, y + 0.03 * amp, 0.28), (1, 0, -0.4)), reach("R", (-0.18, y + 0.03 * amp, 0.28), (-1, 0, -0.4)),
                   spine=(3, 0, 0), neck=(-10, 0, 0))  # fmt: skip
    return [k0, k1]


def _keys_step(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    # Arms swinging opposite to the high-knee steps (the right arm forward with the left knee).
    fwd = Arm((0.10, -0.85, 0.55 * max(amp, 0.7)), 75.0 + 8 * j[1], (0, 1, 0.3))
    back = Arm((0.10, -0.95, -0.35), 30.0, (0, 0, 1))
    k0 = UpperPose(back, _mirror_arm(fwd), spine=(3, 0, 6), neck=(4, 0, 0))
    return [k0, mirror_pose(k0)]


def _keys_shake(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    # Elbows bent low at the sides; the shimmy itself is added by the dance (fast chest twist).
    y = -0.40 + 0.03 * j[0]
    k0 = UpperPose(reach("L", (0.30, y, 0.20), (1, -0.5, -0.2)), reach("R", (-0.30, y, 0.20), (-1, -0.5, -0.2)),
                   spine=(4, 0, 0), neck=(4, 0, 0), collars=6)  # fmt: skip
    k1 = UpperPose(reach("L", (0.31, y + 0.02, 0.18), (1, -0.5, -0.2)), reach("R", (-0.31, y + 0.02, 0.18), (-1, -0.5, -0.2)),
                   spine=(2, 0, 0), neck=(0, 0, 0), collars=10)  # fmt: skip
    return [k0, k1]


def _keys_stop(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    # Both hands pushed forward at shoulder height, palms out (wrists bent back), a small push
    # on every beat; the legs freeze (see choreograph).
    x, y = 0.17 + 0.02 * j[0], 0.0 + 0.03 * j[1]
    k0 = UpperPose(reach("L", (x, y, 0.47), (1, -1, 0), -55), reach("R", (-x, y, 0.47), (-1, -1, 0), -55),
                   spine=(2, 0, 0), neck=(0, 0, 0))  # fmt: skip
    k1 = UpperPose(reach("L", (x, y, 0.43), (1, -1, 0), -50), reach("R", (-x, y, 0.43), (-1, -1, 0), -50),
                   spine=(0, 0, 0), neck=(-3, 0, 0))  # fmt: skip
    return [k0, k1]


def _keys_heart(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    # Both hands on the heart (the left chest), pulsing toward it on the beat.
    y = -0.17 + 0.02 * j[0]
    k0 = UpperPose(reach("L", (0.13, y, 0.10), (1, -1, 0)), reach("R", (0.03, y + 0.02, 0.11), (-1, -1, 0)),
                   spine=(2, 0, 4), neck=(6, 4, 0))  # fmt: skip
    k1 = UpperPose(reach("L", (0.13, y, 0.13), (1, -1, 0)), reach("R", (0.03, y + 0.02, 0.14), (-1, -1, 0)),
                   spine=(-2, 0, 4), neck=(2, 4, 0))  # fmt: skip
    return [k0, k1]


def _keys_back(j: np.ndarray, amp: float, down_arm_l: Arm, down_arm_r: Arm) -> list[UpperPose]:
    # Arms low and a little back; the legs step back and the torso leans back (choreograph).
    a = Arm((0.18 + 0.03 * j[0], -0.95, -0.30), 20.0, (0, 0, 1))
    k0 = UpperPose(a, _mirror_arm(a), spine=(-BACK_LEAN_DEG, 0, 0), neck=(8, 0, 0))
    a1 = Arm((0.20, -0.95, -0.22 - 0.06 * amp), 25.0, (0, 0, 1))
    k1 = UpperPose(a1, _mirror_arm(a1), spine=(-BACK_LEAN_DEG + 4, 0, 0), neck=(6, 0, 0))
    return [k0, k1]


_GESTURE_KEYS = {
    "up": _keys_up,
    "down": _keys_down,
    "clap": _keys_clap,
    "wave": _keys_wave,
    "point": _keys_point,
    "no": _keys_no,
    "fly": _keys_fly,
    "left": _keys_left,
    "right": _keys_right,
    "jump": _keys_jump,
    "turn": _keys_turn,
    "drop": _keys_drop,
    "step": _keys_step,
    "shake": _keys_shake,
    "stop": _keys_stop,
    "heart": _keys_heart,
    "back": _keys_back,
}


# ----------------------------------------------------------------------------------------------
# Leg moves: per beat, where each foot goes


@dataclass(frozen=True)
class Step:
    """What happens on one beat of a leg move (positions in the dancer frame: x left, z forward).

    ``foot``: "L", "R", "B" (both: a jump, ``to`` for the left foot and ``to_r`` for the right)
    or None (no foot moves); ``to``: target (x, z) of that foot, metres; ``air``: height (m) the
    foot is held at on the beat (0 = planted); ``arc``: lift height (m) of a stepping foot at
    mid-step, also for a step in place (for a jump, the flight height of the whole body, airborne
    for at most ``JUMP_AIR_S`` before landing on the beat); ``weight``: share of the body over the
    left foot on the beat; ``bounce``: knee-dip factor; ``turn``: heading change over this beat,
    degrees; ``lead``: how far (share of ``turn``) a turning step's foot points ahead of the new
    heading; ``fwd``: forward swing (m) of a stepping foot at mid-step (high knees).
    """

    foot: str | None = None
    to: tuple[float, float] = (0.0, 0.0)
    air: float = 0.0
    arc: float = 0.0
    weight: float = 0.5
    bounce: float = 1.0
    turn: float = 0.0
    to_r: tuple[float, float] = (0.0, 0.0)
    lead: float = 0.5
    fwd: float = 0.0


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
        o, h = 0.12 + 0.3 * (w - 0.11), 0.025 + 0.3 * (arc - 0.05)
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
            out.append(replace(st, to=(-st.to_r[0], st.to_r[1]), to_r=(-st.to[0], st.to[1]),
                               weight=1.0 - st.weight, turn=-st.turn))  # fmt: skip
        else:
            out.append(replace(st, foot={"L": "R", "R": "L", None: None}[st.foot], to=(-st.to[0], st.to[1]),
                               weight=1.0 - st.weight, turn=-st.turn))  # fmt: skip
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
    knee_lift: float = 0.12  # foot height of a knee lift (below the "step" gesture's high knees)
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
        knee_lift=float(rng.uniform(0.10, 0.14)),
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


HALF_TIME_BPM = 125.0  # above this the groove's main accent falls on every other beat
# Above this the strokes are sharper (smootherstep of the easing, feet on a double smootherstep):
# beats (or ticks) shorter than ~0.7 s need a deep, narrow speed dip on the beat to survive the
# metrics' σ = 5 frames smoothing; slower songs keep the softer, more continuous groove.
SHARP_BPM = 85.0
JUMP_AIR_S = 0.32  # seconds a jump is airborne at most (mid-beat: it lands before the beat)
SECTION_ENERGY = {"intro": 0.55, "verse": 0.7, "chorus": 0.9, "bridge": 0.65, "outro": 0.55}
BASE_TURN_MAX_BPM = 120.0  # no base-dance turns above this tempo (they would spin too fast)


def _accent_cycle(tempo: float) -> int:
    """Beats per cycle of the body's main accent: 1 up to ``HALF_TIME_BPM``, else 2 (half
    time), so the motion beats (joint-speed minima after the metrics' σ = 5 frames smoothing)
    stay at least ~14 frames apart and survive it. (A 4-beat upper-body accent at the fastest
    tempos was tried: it fights the legs' 2-beat steps and locks worse.)"""
    return 1 if tempo <= HALF_TIME_BPM else 2


def _beat_energy(plan: SongPlan, beats: np.ndarray, bar_of_section: dict) -> np.ndarray:
    """Loudness (0..1) at beat indices ``beats``: the recording's measured energy, or for MIDI
    songs (no measurement) the section's level, which follows the renderer's velocities."""
    beats = np.asarray(beats, dtype=np.float64)
    if plan.energy is not None:
        return np.clip(plan.energy_at_beats(beats), 0.0, 1.0)
    out = np.full(beats.shape, 0.7)
    for i, k in enumerate(beats.reshape(-1)):
        sec = bar_of_section.get(int(max(k - 1e-6, 0) // 4))
        if sec is not None:
            out.reshape(-1)[i] = SECTION_ENERGY.get(sec[0].name, 0.7)
    return out


def _gain(energy: np.ndarray) -> np.ndarray:
    """How big the dancer moves for a loudness (0..1): 0.45 when silent, 1.0 at 0.7 (a MIDI
    verse), 1.25 at full loudness, piecewise linear."""
    e = np.clip(np.asarray(energy, dtype=np.float64), 0.0, 1.0)
    return np.where(e <= 0.7, 0.45 + 0.55 * e / 0.7, 1.0 + 0.25 * (e - 0.7) / 0.3)


def _scaled_style(st: DanceStyle, g: float) -> DanceStyle:
    """The style with its step sizes scaled by an energy gain ``g`` (lifts capped below the
    thresholds of the "jump" and "step" gesture detectors)."""
    return replace(
        st, step_c=st.step_c * g, side_step=st.side_step * g, arc=min(st.arc * g, 0.10),
        knee_lift=min(st.knee_lift * g, 0.14),
    )  # fmt: skip


def _stage_spot(i: int, rng: np.random.Generator) -> np.ndarray:
    """The ``i``-th spot the dancer travels to, (x, z) metres from the centre of the stage: the
    quarters round the stage (front left, front right, back right, back left; one coordinate
    changes side per move, so a move travels at most ~0.45 m), 0.1-0.22 m across and
    0.16-0.22 m deep."""
    sx, sz = ((1, 1), (-1, 1), (-1, -1), (1, -1))[i % 4]
    return np.array([sx * rng.uniform(0.10, 0.22), sz * rng.uniform(0.16, 0.22)])


def _body_steps(gesture: str, n: int, first_tick: int, st: DanceStyle, tempo: float,
                jitter: np.ndarray, tick: int = 1) -> list[Step]:  # fmt: skip
    """The legs of a whole-body gesture over ``n`` ticks (a tick = ``tick`` beats: 1, or 2 in
    half time): ``Step`` s landing on ticks ``first_tick`` .. ``first_tick + n - 1``."""
    w = st.stance
    out: list[Step] = []
    for q in range(n):
        k = first_tick + q
        if gesture == "jump":
            # Jump on every beat, or on every other (even) beat above 120 BPM; land on the beat.
            if tick == 2 or tempo <= 120.0 or k % 2 == 0:
                out.append(
                    Step("B", (w, 0.0), arc=JUMP_HEIGHT + 0.01 * jitter[q % 6], bounce=1.3, to_r=(-w, 0.0))
                )
            else:
                out.append(Step(None, bounce=0.8))
        elif gesture == "turn":
            foot = "R" if q % 2 == 0 else "L"
            out.append(Step(foot, (-w if foot == "R" else w, 0.0), arc=st.arc, turn=90.0 * st.turn_dir,
                            weight=0.3 if foot == "R" else 0.7, bounce=0.5))  # fmt: skip
        elif gesture == "step":
            foot = "L" if q % 2 == 0 else "R"
            out.append(Step(foot, (w if foot == "L" else -w, 0.02), arc=HIGH_KNEE + 0.02 * jitter[q % 6], fwd=0.16,
                            weight=0.72 if foot == "L" else 0.28, bounce=0.9))  # fmt: skip
        elif gesture == "back":
            if q == 0:
                out.append(Step("R", (-w, -0.24), arc=st.arc, weight=0.3, bounce=0.6))
            elif q == n - 1:
                out.append(Step("R", (-w, 0.0), arc=st.arc, weight=0.5, bounce=0.6))
            else:
                out.append(Step(None, weight=0.3 if q % 2 else 0.4, bounce=0.6))
        elif gesture == "shake":
            out.append(Step(None, weight=0.45 if q % 2 == 0 else 0.55, bounce=0.7))
        elif gesture == "stop":
            out.append(Step(None, weight=0.5, bounce=0.35))
        elif gesture == "drop":
            out.append(Step(None, weight=0.5, bounce=0.7))
        else:
            raise ValueError(f"{gesture!r} is not a whole-body gesture")
    return out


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
    tm = _dance_timing(plan, float(lines[0].start), st, fps)
    bars = _bar_choreography(plan, lines, st, rng, tm)
    _body_gesture_steps(plan, lines, st, rng, tm, bars)
    keys = _key_states(st, tm, bars)
    feet = _feet(plan, tm, keys)
    gest_aa, gest_w, gesture_label, hip_flex, body_w = _gesture_track(
        lines, plan, tm.times, tm.phi_w, tm.t0, fps, rng, st.arm_amp, beats_per_key=tm.cycle
    )
    pelvis, pel = _pelvis(plan, st, tm, keys, feet, hip_flex, body_w)

    # ---- legs by IK
    num_frames = tm.num_frames
    rots = np.tile(np.eye(3), (num_frames, NUM_JOINTS, 1, 1))
    rots[:, PELVIS] = pel.rot
    for f, (hip, knee, ankle) in (("L", (L_HIP, L_KNEE, L_ANKLE)), ("R", (R_HIP, R_KNEE, R_ANKLE))):
        r_hip, r_knee, r_ankle = solve_leg(f, pelvis, pel.rot, feet.ankle_t[f], feet.foot_rot[f])
        rots[:, hip], rots[:, knee], rots[:, ankle] = r_hip, r_knee, r_ankle
    _upper_body(rots, st, rng, tm, bars, feet, pel, gest_aa, gest_w, body_w["drop"], fps)
    poses = _to_aa(rots).reshape(num_frames, NUM_JOINTS * 3)
    return DanceResult(
        poses=poses,
        trans=pelvis,
        t0=tm.t0,
        planted=feet.planted,
        gesture=gesture_label,
        bar_moves=bars.bar_moves,
    )


def _dance_timing(plan: SongPlan, t0: float, st: DanceStyle, fps: int) -> SimpleNamespace:
    """Frame times from ``t0`` to the end of the music, their beat phase ``phi`` and its eased
    warp ``phi_w`` (the body's slowest moment on the beat), and the legs' key grid ("ticks": a
    step every beat, or every other beat in half time)."""
    t_end = plan.music_end
    num_frames = int(round((t_end - t0) * fps))
    times = t0 + np.arange(num_frames) / fps
    phi = plan.beat_phase(times)  # beats since beat 0 (estimated grids are not uniform)
    beat_idx = np.floor(phi + 1e-9).astype(np.int64)
    frac = np.clip(phi - beat_idx, 0.0, 1.0)
    cycle = _accent_cycle(plan.tempo)
    half_time = cycle > 1
    if half_time:
        # Fast songs: ease over 2 beats, so the body's slowest moment (the motion beat) is every
        # other beat; the knees still bottom out on every beat.
        grp = np.floor(phi / cycle + 1e-9)
        phi_w = cycle * (grp + _smooth(_ease(np.clip(phi / cycle - grp, 0.0, 1.0), max(st.ease, 0.9))))
    elif plan.tempo > SHARP_BPM:
        phi_w = beat_idx + _smooth(_ease(frac, st.ease))
    else:
        phi_w = beat_idx + _ease(frac, st.ease)
    nb = plan.num_beats
    tick = cycle
    nt = nb // tick
    tphi = phi / tick
    t_idx = np.floor(tphi + 1e-9).astype(np.int64)
    t_frac = np.clip(tphi - t_idx, 0.0, 1.0)
    tick_s = np.diff(plan.beat_time_array(np.arange(nt + 2) * tick))  # seconds of tick k -> k + 1
    return SimpleNamespace(
        t0=t0, num_frames=num_frames, times=times, phi=phi, cycle=cycle, half_time=half_time, phi_w=phi_w,
        nb=nb, tick=tick, nt=nt, t_idx=t_idx, t_frac=t_frac, tick_s=tick_s,
    )  # fmt: skip


def _bar_choreography(
    plan: SongPlan, lines: list[SynthLine], st: DanceStyle, rng: np.random.Generator, tm: SimpleNamespace
) -> SimpleNamespace:
    """Per bar: the leg move (steps per tick), the arm pattern (keys per half beat), an
    occasional stepping turn, and where on the stage the dancer is (home offsets per tick)."""
    nt, nb, tick, half_time = tm.nt, tm.nb, tm.tick, tm.half_time
    bar_of_section = {}
    for sec in plan.sections:
        for b in range(sec.num_bars):
            bar_of_section[sec.start_bar + b] = (sec, b)
    first_bar = int(round(float(plan.beat_phase(tm.t0)) / 4.0))
    gain_tick = _gain(_beat_energy(plan, np.arange(nt + 1) * tick, bar_of_section))
    keyword_bars = set()
    for ln in lines:
        if ln.gesture is not None:
            keyword_bars.update(range(ln.bar, ln.bar + ln.num_bars))
    bar_moves: list = [None] * plan.num_bars
    steps: list[Step] = [Step() for _ in range(nt + 1)]
    arm_keys: list[UpperPose | None] = [None] * (2 * nb + 3)
    turn_bars: set[int] = set()
    # The dancer wanders about the stage: a phrase whose move steps with both feet early on may
    # start from a new spot (its first steps travel there). Home offsets per tick, metres (x, z).
    home_off = np.zeros((nt + 1, 2))
    spot = np.zeros(2)
    n_spots = int(rng.integers(0, 4))
    tpb = 4 // tick  # ticks per bar
    mbars = 2 * tick  # bars per 8-step move
    g_move = 1.0
    move: list[Step] = []
    for bar in range(first_bar, plan.num_bars):
        sec, b = bar_of_section[bar]
        phrase = b // mbars
        leg, arms, mirrored = st.moves[sec.name][phrase % len(st.moves[sec.name])]
        if phrase % 2 == 1:
            mirrored = not mirrored
        if b % 4 == 0 and not half_time and bar not in turn_bars:
            # A slow stepping turn now and then (a full turn over 4 bars, <= 45 deg/s), only on
            # bars free of gesture lines (gestures are performed facing the camera).
            span = set(range(bar, bar + 4))
            if (
                plan.tempo <= BASE_TURN_MAX_BPM
                and b + 4 <= sec.num_bars
                and not (span & keyword_bars)
                and rng.random() < (0.6 if sec.name in ("bridge", "outro") else 0.3)
            ):
                turn_bars |= span
        if bar in turn_bars:
            leg = "turn"
        if b % mbars == 0 or bar == first_bar:
            group = b - b % mbars
            g_move = float(np.mean(gain_tick[min(bar * tpb + 1, nt) : min(bar * tpb + 1 + 8, nt + 1)]))
            move = leg_move(leg, _scaled_style(st, g_move))
            if leg == "turn":
                move = [replace(m, turn=22.5 * st.turn_dir) for m in move]
            if group + mbars > sec.num_bars and leg in ("grapevine", "turn", "step_touch"):
                move = leg_move("bounce", st)  # no room to travel and come back: bounce
            if mirrored:
                move = mirror_move(move)
        if b % 2 == 0 and leg in ("step_touch", "march", "grapevine", "knee_lift", "kick", "jack", "turn"):
            # Every 2-bar phrase of a stepping move: go to the next quarter of the stage (round
            # the stage; the move's next steps travel there):
            # the feet then cover both floor directions, which levelling a tilted camera needs
            # (its robust plane fit wants well over 10 cm of spread each way).
            spot = _stage_spot(n_spots, rng)
            n_spots += 1
        pos_in = (b % mbars) * tpb
        for k in range(tpb):
            if bar * tpb + k + 1 <= nt:
                steps[bar * tpb + k + 1] = move[pos_in + k]
                home_off[bar * tpb + k + 1] = spot
        bar_moves[bar] = (leg, arms)
        _arm_keys_of_bar(arm_keys, arms, mirrored, st, g_move, bar, b, tm)
    return SimpleNamespace(
        bar_moves=bar_moves, steps=steps, arm_keys=arm_keys, home_off=home_off, n_spots=n_spots,
        gain_tick=gain_tick, start_tick=first_bar * tpb,
    )  # fmt: skip


def _arm_keys_of_bar(
    arm_keys: list,
    arms: str,
    mirrored: bool,
    st: DanceStyle,
    g_move: float,
    bar: int,
    b: int,
    tm: SimpleNamespace,
) -> None:
    """The bar's arm keys (in place): the section's pattern, scaled by the loudness."""
    keys, per_beat = arm_pattern(arms, st.arm_amp * g_move, st.elbow)
    if mirrored:
        keys = [mirror_pose(k) for k in keys]
    cycle = tm.cycle
    for hk in range(8):
        j = bar * 8 + hk
        if tm.half_time:  # one key every ``cycle`` beats: the arms turn round on those only
            if hk % (2 * cycle) == 0:
                arm_keys[j] = keys[(hk // (2 * cycle) + b * 4 // cycle) % len(keys)]
        elif per_beat == 2:
            arm_keys[j] = keys[(hk + b * 8) % len(keys)]
        elif hk % 2 == 0:
            arm_keys[j] = keys[(hk // 2 + b * 4) % len(keys)]


def _body_gesture_steps(
    plan: SongPlan, lines: list[SynthLine], st: DanceStyle, rng: np.random.Generator, tm: SimpleNamespace,
    bars: SimpleNamespace,
) -> None:  # fmt: skip
    """Whole-body gestures take over the legs while their line lasts (in place)."""
    nt, tick, steps, home_off = tm.nt, tm.tick, bars.steps, bars.home_off
    for ln in lines:
        if ln.gesture not in BODY_GESTURES:
            continue
        sb = int(round(float(plan.beat_phase(ln.start)) / tick))
        eb = min(int(round(float(plan.beat_phase(ln.end)) / tick)), nt)
        if eb <= sb:
            continue
        jit = rng.uniform(-1, 1, size=6)
        seq = _body_steps(ln.gesture, eb - sb, sb + 1, st, plan.tempo, jit, tick)
        start_off, end_off = home_off[sb].copy(), home_off[sb].copy()
        if ln.gesture in ("step", "jump"):
            # Travelling steps (and jumps): cross to the next quarter of the stage.
            end_off = _stage_spot(bars.n_spots, rng)
            bars.n_spots += 1
        for q, s in enumerate(seq):
            steps[sb + 1 + q] = s
            home_off[sb + 1 + q] = start_off + (end_off - start_off) * min(
                1.0, (q + 1) / max(1, len(seq) - 1)
            )


def _key_states(st: DanceStyle, tm: SimpleNamespace, bars: SimpleNamespace) -> SimpleNamespace:
    """Feet and pelvis key states per tick: where each foot is and points, its lift, the
    weight between the feet, the knee bounce, the heading and jump heights."""
    nt, steps, home_off = tm.nt, bars.steps, bars.home_off
    home_l, home_r = np.array([st.stance, 0.0]), np.array([-st.stance, 0.0])
    pos = {"L": np.zeros((nt + 1, 2)), "R": np.zeros((nt + 1, 2))}
    air = {"L": np.zeros(nt + 1), "R": np.zeros(nt + 1)}
    arc = {"L": np.zeros(nt + 1), "R": np.zeros(nt + 1)}
    fwd = {"L": np.zeros(nt + 1), "R": np.zeros(nt + 1)}
    yaw = {"L": np.zeros(nt + 1), "R": np.zeros(nt + 1)}
    weight = np.full(nt + 1, 0.5)
    bounce = np.ones(nt + 1)
    heading = np.zeros(nt + 1)
    flight = np.zeros(nt + 1)  # jump height of the interval ending on each tick
    cur = {"L": home_l.copy(), "R": home_r.copy()}
    cur_yaw = {"L": math.radians(st.turn_out), "R": -math.radians(st.turn_out)}
    psi = 0.0
    for k in range(nt + 1):
        s = steps[k] if k > bars.start_tick else Step()
        psi_new = psi + math.radians(s.turn)
        if s.foot == "B":
            for f, target in (("L", s.to), ("R", s.to_r)):
                cur[f] = np.array(target, dtype=np.float64) + home_off[k]
            flight[k] = s.arc
        elif s.foot is not None:
            to = np.array(s.to, dtype=np.float64) + home_off[k]
            out = math.radians(st.turn_out) * (1 if s.foot == "L" else -1)
            if s.turn != 0.0:
                # Stepping turn: the foot lands at its home spot around the turned heading and
                # points ahead by ``lead`` of a step, so the hip twists little while planted;
                # the last two steps of a turn close onto the final heading.
                home = home_l if s.foot == "L" else home_r
                c, sn = math.cos(psi_new), math.sin(psi_new)
                to = np.array([c * home[0] + sn * home[1], -sn * home[0] + c * home[1]]) + home_off[k]
                nxt = [steps[q].turn if q <= nt else 0.0 for q in (k + 1, k + 2)]
                lead = 0.0 if nxt[0] == 0.0 else (0.75 if nxt[1] == 0.0 else s.lead)
                cur_yaw[s.foot] = psi_new + math.radians(s.turn) * lead + out
            elif abs(math.remainder(psi, 2 * math.pi)) < 1e-6:
                cur_yaw[s.foot] = out + psi
            cur[s.foot] = to
            air[s.foot][k] = s.air
            arc[s.foot][k] = s.arc
            fwd[s.foot][k] = s.fwd
        for f in ("L", "R"):
            pos[f][k] = cur[f]
            yaw[f][k] = cur_yaw[f]
        weight[k] = s.weight
        bounce[k] = s.bounce * bars.gain_tick[k]
        heading[k] = psi_new
        psi = psi_new
    return SimpleNamespace(
        pos=pos,
        air=air,
        arc=arc,
        fwd=fwd,
        yaw=yaw,
        weight=weight,
        bounce=bounce,
        heading=heading,
        flight=flight,
    )


def _feet(plan: SongPlan, tm: SimpleNamespace, keys: SimpleNamespace) -> SimpleNamespace:
    """Per frame: each ankle's target and foot rotation between its tick keys (stepping arcs,
    jumps airborne mid-tick), which feet are planted, and the heading."""
    nt, t_idx, t_frac, tick_s, num_frames = tm.nt, tm.t_idx, tm.t_frac, tm.tick_s, tm.num_frames
    pos, air, arc, fwd, yaw, heading, flight = (
        keys.pos,
        keys.air,
        keys.arc,
        keys.fwd,
        keys.yaw,
        keys.heading,
        keys.flight,
    )
    k0 = np.clip(t_idx, 0, nt - 1)
    k1 = k0 + 1
    e_feet = _smooth(_smooth(t_frac)) if plan.tempo > SHARP_BPM else _smooth(t_frac)
    # Jumps are airborne around the middle of the tick: take off after the knee bend on one
    # beat, land before the next, whose knee bend (the motion beat) absorbs the landing.
    air_share = np.clip(JUMP_AIR_S / np.maximum(tick_s[np.clip(k0, 0, len(tick_s) - 1)], 1e-3), 0.0, 0.7)
    s_air = np.clip((t_frac - 0.5 * (1.0 - air_share)) / air_share, 0.0, 1.0)
    jump_prof = 4.0 * s_air * (1.0 - s_air)
    is_jump = flight[k1] > 0
    psi_f = heading[k0] + (heading[k1] - heading[k0]) * e_feet
    fwd_dir = np.stack([np.sin(psi_f), np.cos(psi_f)], -1)
    ankle_t = {}
    foot_rot = {}
    planted = np.zeros((num_frames, 2), dtype=bool)
    for i, f in enumerate(("L", "R")):
        p0, p1 = pos[f][k0], pos[f][k1]
        u = np.where(is_jump, _smooth(s_air), e_feet)  # jumping feet travel only in the air
        xz = p0 + (p1 - p0) * u[:, None]
        h0, h1 = air[f][k0], air[f][k1]
        bump = np.sin(math.pi * e_feet)
        stepping = (arc[f][k1] > 0) & (h0 == 0) & (h1 == 0) & ~is_jump
        lift = h0 + (h1 - h0) * e_feet + np.where(stepping, arc[f][k1], 0.0) * bump
        lift = lift + np.where(is_jump, flight[k1] * jump_prof, 0.0)
        xz = xz + (np.where(stepping, fwd[f][k1], 0.0) * bump)[:, None] * fwd_dir
        # Lifted feet point the toes down a little; planted feet are flat.
        y = ANKLE_HEIGHT + lift
        ankle_t[f] = np.stack([xz[:, 0], y, xz[:, 1]], -1)
        yw = yaw[f][k0] + (yaw[f][k1] - yaw[f][k0]) * e_feet
        pitch = np.clip(lift / 0.25, 0, 1) * math.radians(25)
        foot_rot[f] = _ry_batch(yw) @ _rx_batch(pitch)
        # Planted: on the floor and not moving to the next frame nor from the previous one.
        still = np.ones(num_frames, dtype=bool)
        if num_frames > 1:
            same = (np.abs(np.diff(ankle_t[f], axis=0)).max(axis=1) < 1e-12) & (np.abs(np.diff(yw)) < 1e-12)
            still[:-1] &= same
            still[1:] &= same
        planted[:, i] = (lift <= 1e-12) & still
    return SimpleNamespace(
        k0=k0, k1=k1, e_feet=e_feet, is_jump=is_jump, jump_prof=jump_prof, psi_f=psi_f, fwd_dir=fwd_dir,
        ankle_t=ankle_t, foot_rot=foot_rot, planted=planted,
    )  # fmt: skip


def _pelvis(
    plan: SongPlan, st: DanceStyle, tm: SimpleNamespace, keys: SimpleNamespace, feet: SimpleNamespace,
    hip_flex: np.ndarray, body_w: dict,
) -> tuple[np.ndarray, SimpleNamespace]:  # fmt: skip
    """The pelvis position (T, 3) over the feet (weight shift, knee dip on the beat, squat, jump,
    within reach of both ankles) and its rotation and sway terms."""
    k0, k1, e_feet, ankle_t, fwd_dir = feet.k0, feet.k1, feet.e_feet, feet.ankle_t, feet.fwd_dir
    weight, bounce, flight = keys.weight, keys.bounce, keys.flight
    phi, phi_w, half_time, psi_f, num_frames = tm.phi, tm.phi_w, tm.half_time, feet.psi_f, tm.num_frames
    is_jump, jump_prof = feet.is_jump, feet.jump_prof
    w_drop, w_back, w_shake = body_w["drop"], body_w["back"], body_w["shake"]
    w = weight[k0] + (weight[k1] - weight[k0]) * e_feet
    mid = 0.5 * (ankle_t["L"][:, [0, 2]] + ankle_t["R"][:, [0, 2]])
    span = ankle_t["L"][:, [0, 2]] - ankle_t["R"][:, [0, 2]]
    pel_xz = mid + span * (w[:, None] - 0.5) * 0.75
    # Squat: the hips sit back; lean back: the hips push forward.
    pel_xz = pel_xz + fwd_dir * (0.05 * w_back - 0.08 * w_drop)[:, None]
    sway = (w - 0.5) * 2.0  # -1 on the right foot .. +1 on the left foot
    n_shim = max(2, int(round(6.0 * 60.0 / plan.tempo)))  # shimmy twists per beat, ~6 Hz
    shim = math.radians(SHIMMY_DEG) * w_shake * np.sin(2 * math.pi * n_shim * phi)
    pel_yaw = psi_f + math.radians(4.0) * sway * st.arm_amp - 0.4 * shim
    pel_roll = -math.radians(3.5) * sway
    pel_pitch = math.radians(st.lean)
    extra_pitch = hip_flex + math.radians(16.0) * w_drop - math.radians(6.0) * w_back
    pel_rot = _ry_batch(pel_yaw) @ _rx_batch(pel_pitch + extra_pitch) @ _rz_batch(pel_roll)
    # Knees dip on every beat: bottom exactly on the beat. In half time the dip is deeper and
    # runs on the 2-beat warp (slow into the even beats, a quick bounce through the odd ones),
    # which measured a clearly better beat lock at 165-200 BPM than a 2-beat dip.
    dip_depth = st.bounce * (bounce[k0] + (bounce[k1] - bounce[k0]) * e_feet)
    dip = dip_depth * (0.6 if half_time else 0.5) * (1.0 + np.cos(2 * math.pi * phi_w))
    straight = ANKLE_HEIGHT + 0.88
    # Jumps: the body flies as high as the feet lift (feet and pelvis leave and land together).
    want_y = straight - st.stand - dip + np.where(is_jump, flight[k1] * jump_prof, 0.0) - SQUAT_DEPTH * w_drop
    # Reach limit: each hip must stay within reach of its ankle target.
    limit = np.full(num_frames, np.inf)
    for f, hip, table in (("L", L_HIP, _KNEE_DL), ("R", R_HIP, _KNEE_DR)):
        hoff = np.einsum("tij,j->ti", pel_rot, _OFF[hip])
        horiz = np.linalg.norm(np.stack([pel_xz[:, 0] + hoff[:, 0], pel_xz[:, 1] + hoff[:, 2]], -1)
                               - ankle_t[f][:, [0, 2]], axis=-1)  # fmt: skip
        reach_d = table[0] * 0.985
        vert = np.sqrt(np.maximum(reach_d**2 - horiz**2, 0.0))
        limit = np.minimum(limit, ankle_t[f][:, 1] + vert - hoff[:, 1])
    k_soft = 0.015
    pel_y = -k_soft * np.logaddexp(-want_y / k_soft, -limit / k_soft)
    pelvis = np.stack([pel_xz[:, 0], pel_y, pel_xz[:, 1]], -1)
    return pelvis, SimpleNamespace(rot=pel_rot, yaw=pel_yaw, roll=pel_roll, pitch=pel_pitch, shim=shim)


def _upper_body(
    rots: np.ndarray, st: DanceStyle, rng: np.random.Generator, tm: SimpleNamespace, bars: SimpleNamespace,
    feet: SimpleNamespace, pel: SimpleNamespace, gest_aa: np.ndarray, gest_w: np.ndarray, w_drop: np.ndarray,
    fps: int,
) -> None:  # fmt: skip
    """Upper-body rotations into ``rots`` (in place): the base arm pattern eased by loudness, the
    gestures over it, a slow drift, and the spine countering the pelvis."""
    k0, k1, e_feet, gain_tick, num_frames = feet.k0, feet.k1, feet.e_feet, bars.gain_tick, tm.num_frames
    pel_roll, pel_yaw, pel_pitch, shim, psi_f = pel.roll, pel.yaw, pel.pitch, pel.shim, feet.psi_f
    upper = _catmull_rom(_fill_keys(bars.arm_keys), 2.0 * tm.phi_w)  # (T, 24, 3)
    # Loudness: quieter passages pull the base pattern toward the rest pose (louder ones already
    # drew bigger patterns; no extrapolation past them, which would leave the joint ranges).
    g_frame = np.minimum(gain_tick[k0] + (gain_tick[k1] - gain_tick[k0]) * e_feet, 1.0)
    rest = np.repeat(_to_aa(upper_pose_matrices(UpperPose(REST_L, REST_R)))[None], len(upper), axis=0)
    upper = _slerp_aa(rest, upper, g_frame)

    upper = _slerp_aa(upper, gest_aa, gest_w)

    # Slow "breathing" drift on the upper body (smooth noise, a few degrees).
    drift = _smooth_noise(rng, num_frames, (len(UPPER_JOINTS), 3), st.noise, fps)
    up_m = _to_mat(upper[:, list(UPPER_JOINTS)]) @ _to_mat(drift)
    rots[:, list(UPPER_JOINTS)] = up_m
    # The spine counters most of the pelvis's sway so the chest faces the heading; a squat keeps
    # half of its forward tip, "shake" twists the chest against the hips.
    counter = (
        _rz_batch(-pel_roll * 0.8)
        @ _ry_batch(-(pel_yaw - psi_f) * 0.7 + 0.6 * shim)
        @ _rx_batch(-pel_pitch * 0.6 - math.radians(12.0) * w_drop)
    )
    rots[:, SPINE1] = counter @ rots[:, SPINE1]
    rots[:, SPINE3] = _ry_batch(0.4 * shim) @ rots[:, SPINE3]


def _gesture_track(
    lines: list[SynthLine], plan: SongPlan, times: np.ndarray, phi_w: np.ndarray, t0: float, fps: int,
    rng: np.random.Generator, amp: float, beats_per_key: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:  # fmt: skip
    """Per keyword line a key track of its gesture (one key every ``beats_per_key`` beats; claps
    every beat), blended in over the ``beats_per_key`` beats before the line and out over its
    last ones. Returns (gesture pose (T, 24, 3)
    axis-angle, its weight (T,), the gesture index per frame inside lines (T,) or -1, the extra
    hip flexion (T,) radians of the "down" gesture, and per whole-body gesture its weight (T,))."""
    from ..core.keywords import KEYWORDS

    num_frames = len(times)
    gest_aa = np.zeros((num_frames, NUM_JOINTS, 3))
    hip_flex = np.zeros(num_frames)
    gest_w = np.zeros(num_frames)
    body_w = {g: np.zeros(num_frames) for g in BODY_GESTURES}
    gesture_label = np.full(num_frames, -1, dtype=np.int64)
    for ln in lines:
        if ln.gesture is None:
            continue
        jitter = rng.uniform(-1, 1, size=6)
        keys = gesture_keys(ln.gesture, jitter, amp)
        # One key per beat: every stroke of the gesture starts and ends on a beat.
        start_key = int(round(float(plan.beat_phase(ln.start))))
        end_key = int(round(float(plan.beat_phase(ln.end))))
        # Claps keep one key per beat in half time too (a clap every other beat, as listeners
        # clap): with a key every 2 beats the hands would meet only every 4 beats.
        kb = 1 if ln.gesture == "clap" else beats_per_key
        n = -(-(end_key - start_key) // kb)
        track = np.stack([_to_aa(upper_pose_matrices(keys[q % len(keys)])) for q in range(len(keys))])
        idx = np.arange(-2, n + 3)
        track = _unwrap_aa(track[np.clip(idx, 0, None) % len(keys)])
        # Blend in over the ``beats_per_key`` beats before the line and out over its last ones,
        # in the warped phase: the blend is fastest between beats and still on them.
        sel = (phi_w >= start_key - beats_per_key - 1e-9) & (phi_w <= end_key + 1e-9)
        fr = np.nonzero(sel)[0]
        if len(fr) == 0:
            continue
        pk = np.clip((phi_w[fr] - start_key) / kb, -2.0, n + 2.0) + 2.0
        g = _catmull_rom(track, pk)
        tf = times[fr]
        wi = np.clip((phi_w[fr] - (start_key - beats_per_key)) / beats_per_key, 0, 1) * np.clip(
            (end_key - phi_w[fr]) / beats_per_key, 0, 1
        )
        wi = _smooth(wi)
        prev = gest_w[fr]
        fresh = prev <= 1e-9
        mix = np.where(fresh, 1.0, wi / np.maximum(prev + wi, 1e-9))
        gest_aa[fr] = np.where(fresh[:, None, None], g, _slerp_aa(gest_aa[fr], g, mix))
        gest_w[fr] = np.minimum(1.0, prev + wi)
        if ln.gesture == "down":
            hip_flex[fr] += wi * math.radians(HIP_FLEX_DOWN)
        if ln.gesture in body_w:
            body_w[ln.gesture][fr] = np.minimum(1.0, body_w[ln.gesture][fr] + wi)
        inside = (tf >= ln.start - 1e-9) & (tf < ln.end - 1e-9)
        gesture_label[fr[inside]] = KEYWORDS.index(ln.gesture)
    return gest_aa, gest_w, gesture_label, hip_flex, body_w


def _fill_keys(keys: list[UpperPose | None]) -> np.ndarray:
    """Axis-angle key array (K, 24, 3) from key poses on the half-beat grid. Beat-grid (or
    2-beat) patterns leave keys empty: those get the Catmull-Rom spline of their filled
    neighbours at their place (so the spline is the pattern's own spline); keys before the
    first / after the last are held."""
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
            tau = (k - filled[i - 1]) / (filled[i] - filled[i - 1])
            out[k] = 0.5 * (2 * p1 + (p2 - p0) * tau + (2 * p0 - 5 * p1 + 4 * p2 - p3) * tau**2
                            + (3 * p1 - p0 - 3 * p2 + p3) * tau**3)  # fmt: skip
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
    "ARM_PATTERNS", "BODY_GESTURES", "LEG_MOVES", "Arm", "DanceResult", "DanceStyle", "Step", "UpperPose",
    "arm_pattern", "choreograph", "draw_style", "gesture_keys", "leg_move", "mirror_move", "mirror_pose",
    "reach", "solve_leg", "upper_pose_matrices",
]  # fmt: skip
