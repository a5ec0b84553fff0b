"""Foot-contact clean-up: lock each foot in contact to a fixed world position (two-bone leg IK).

Generated dances tend to *skate*: a foot the model itself labels as planted (the 4 contact
channels of the 151-d features, :mod:`justlmd.lmd_dataset.core.motion`) still drifts a few millimetres to
centimetres per frame. :func:`foot_lock` removes that drift as a post-process on SMPL motion in the
canonical world (y-up, metres, ground at ``floor_height``, 30 fps):

1. **Contacts.** Per foot, the contact probabilities (``(T, 4)``: l_ankle, r_ankle, l_foot (toe),
   r_foot, as in the features; or ``(T, 2)``: left, right) are cleaned by :func:`clean_contacts`:
   hysteresis around ``threshold``, gaps of at most ``max_gap_frames`` filled, segments shorter
   than ``min_contact_frames`` dropped. With 4 channels a foot is in contact when its ankle *or*
   its toe is. With ``kinematic_contacts`` (the default) a foot joint also counts as planted
   where the motion itself plants it (:func:`kinematic_contacts`: slower than the features'
   contact threshold and near the floor): a model marks fewer contacts than its feet make (the
   real-dancer model: 25-90 % of the frames where its feet are slow), and the unmarked ones skate.
   Kinematic contacts are not gap-filled: a foot that is up for a frame or two (a tap) stays up
   (bridging those gaps held the real-dancer model's feet down through its quick steps: foot
   sliding 0.083 instead of 0.132 cm, but FID_g 20.7 instead of 19.5 against held-out dancers).
2. **Targets.** Per contact segment the ankle's anchor is the robust mean (median, then the mean
   of the points near it) of its world position over the segment's ankle-contact frames (heel
   down; all frames when there are none), kept at or above the floor. With ``lock_heading`` the
   foot's heading (yaw) is held at the segment's mean heading as well. The toe's anchor is where
   the toe sits on that anchored foot. Per frame the ankle target is
   ``alpha * ankle_anchor + (1 - alpha) * (toe_anchor - R_foot(t) @ toe_offset)``, ``alpha`` the
   (smoothed) share of the ankle channel in the frame's contact: a flat foot holds its ankle, a
   foot on its toes (heel raised) pivots about its fixed toe, and a foot that does not rotate is
   not moved by a change of ``alpha``. With 2 channels ``alpha = 1``. Targets never go below the
   floor. A segment over which the foot *creeps* is first cut (:func:`split_drifting`) at the
   frame where both its ankle and its toe are more than ``max_drift`` from where the piece began
   (horizontally), and each piece gets its own anchor, the pieces touching: a contact channel can
   stay on for seconds while the dance walks off (the real-dancer model: 7.5 s, the ankle 0.77 m
   away by the end), and one anchor for all of it stretches the leg and makes the foot jump when
   it is let go (13 cm more in one frame than the unlocked dance on that song).
3. **Blending.** Inside a segment the correction ``delta = target - ankle`` is applied in full;
   outside it fades out with a smoothstep from its value at the segment's edge frame over
   ``blend_frames`` frames, or longer where a large correction would otherwise add more than
   ``max_blend_speed`` to the foot's speed. Between two segments of the same foot whose fades
   would overlap, the two edge corrections cross-fade over the gap (weights summing to 1); where
   even that would be too fast, the lock is released over the segments' facing edges as well.
   The correction is continuous everywhere, so nothing pops. Frames outside every segment and
   every fade are returned bit for bit.
4. **IK.** Analytic two-bone IK on hip–knee–ankle with the exact skeleton offsets
   (:data:`justlmd.lmd_dataset.core.skeleton.REST_OFFSETS`) and the forward kinematics of
   :mod:`justlmd.lmd_dataset.core.kinematics`: the knee stays in the leg's current bending plane (the current
   knee is the pole vector; a straight leg falls back on the knee's own flexion axis), the knee
   angle follows from the law of cosines, the leg is then swung onto the target, and the ankle's
   local rotation is re-solved so the foot keeps its original **global** orientation (heading
   held, see above): the toe does not swing with the shin. Only the local rotations of hips,
   knees and ankles (joints 1, 2, 4, 5, 7, 8) change; the pelvis (``trans``, joint 0) and
   everything above the legs are untouched. Targets that would stretch the leg beyond both
   ``soft_reach`` × its length and its current extension are approached with a *soft* reach
   limit (the hip–ankle distance saturates smoothly towards full extension), so the knee never
   snaps straight and back, and nothing is NaN; such targets are reached only approximately.

Everything is vectorised over frames (torch float64 on the CPU); a 30 s dance takes a few
milliseconds (``benchmarks/bench_foot_lock.py``).

API: :func:`foot_lock` (SMPL axis-angle in and out), :func:`lock_features` (151-d features in and
out; what :class:`justlmd.pipelines.pipeline_lmd.LMDPipeline` applies), :func:`lock_matrices` (the core on
local rotation matrices), all configured by one frozen :class:`FootLockConfig`; :func:`clean_contacts`,
:func:`contact_segments` and :func:`split_drifting`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import torch

from .kinematics import forward_kinematics, global_rotations
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_rot6d, rot6d_to_matrix
from .skeleton import NUM_JOINTS, REST_OFFSETS

# (hip, knee, ankle, toe) joint indices of the left and right leg; every parent is the previous.
LEGS: tuple[tuple[int, int, int, int], ...] = ((1, 4, 7, 10), (2, 5, 8, 11))
LEG_JOINTS: tuple[int, ...] = (1, 2, 4, 5, 7, 8)  # the joints whose local rotations change

DEFAULT_THRESHOLD = 0.5
DEFAULT_HYSTERESIS = 0.1
DEFAULT_MIN_CONTACT_FRAMES = 3
DEFAULT_MAX_GAP_FRAMES = 2
DEFAULT_BLEND_FRAMES = 5
DEFAULT_MAX_BLEND_SPEED = 0.03  # metres per frame (0.9 m/s at 30 fps) a fade may add to a foot
DEFAULT_SOFT_REACH = 0.95
# A foot joint this close to the floor (metres) that moves less than the contact threshold of the
# 151-d features counts as planted even where the model's own contact channel says otherwise:
# about the 95th percentile of ankle / toe heights on the contact frames of AIST++ dancers
# (ankles 0.159-0.164 m, toes 0.096-0.107 m; every 8th sequence of ../shared/aistpp).
DEFAULT_KINEMATIC_ANKLE_HEIGHT = 0.16
DEFAULT_KINEMATIC_TOE_HEIGHT = 0.10
# A held foot whose ankle *and* toe drift farther than this (metres, horizontally) from where the
# hold began is re-planted there: a model's contact channel can stay on for seconds while its
# foot creeps (the real-dancer model: a 7.5 s contact over which the ankle drifted 0.77 m; held at
# one anchor, the foot jumped 13 cm more in one frame than the unlocked dance did). 0.5 m: on the
# 16 recordings of bench_human it leaves FID, beat lock and foot sliding as they were (0.3 m: beat
# lock 0.318 instead of 0.328; 0.15 m: sliding 0.142 instead of 0.132 cm) and removes that jump.
DEFAULT_MAX_DRIFT = 0.5
_ALPHA_KERNEL = np.array([1.0, 2.0, 3.0, 2.0, 1.0]) / 9.0  # smoothing of the ankle/toe mix


@dataclass(frozen=True)
class FootLockConfig:
    """The foot lock's settings, checked once (see :func:`foot_lock` for what each one does).

    ``FootLockConfig(blend_frames=8)``, or ``foot_lock(..., blend_frames=8)`` (keyword options
    override a ``config``'s fields).
    """

    threshold: float = DEFAULT_THRESHOLD
    hysteresis: float = DEFAULT_HYSTERESIS
    min_contact_frames: int = DEFAULT_MIN_CONTACT_FRAMES  # frames at 30 fps
    max_gap_frames: int = DEFAULT_MAX_GAP_FRAMES
    blend_frames: int = DEFAULT_BLEND_FRAMES
    max_blend_speed: float = DEFAULT_MAX_BLEND_SPEED  # metres per frame
    floor_height: float | None = 0.0  # metres (y); None: no floor
    soft_reach: float = DEFAULT_SOFT_REACH  # fraction of the leg's length
    lock_heading: bool = True
    kinematic_contacts: bool = True
    kinematic_ankle_height: float = DEFAULT_KINEMATIC_ANKLE_HEIGHT  # metres above the floor
    kinematic_toe_height: float = DEFAULT_KINEMATIC_TOE_HEIGHT  # metres above the floor
    max_drift: float | None = DEFAULT_MAX_DRIFT  # metres; None: one anchor per contact, however long

    def __post_init__(self):
        if self.blend_frames < 0 or self.min_contact_frames < 1 or self.max_gap_frames < 0:
            raise ValueError("blend_frames and max_gap_frames must be >= 0 and min_contact_frames >= 1")
        if not (self.kinematic_ankle_height > 0 and self.kinematic_toe_height > 0):
            raise ValueError(
                "kinematic_ankle_height and kinematic_toe_height must be positive (metres), got "
                f"{self.kinematic_ankle_height} and {self.kinematic_toe_height}"
            )
        if self.max_drift is not None and not self.max_drift > 0:
            raise ValueError(f"max_drift must be positive (metres) or None, got {self.max_drift}")
        if not self.max_blend_speed > 0:
            raise ValueError(
                f"max_blend_speed must be positive (metres per frame), got {self.max_blend_speed}"
            )

    @classmethod
    def resolve(cls, config: FootLockConfig | None = None, **options) -> FootLockConfig:
        """``config`` (default: the defaults) with ``options`` (field names) replacing its fields."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - names)
        if unknown:
            raise TypeError(f"unknown foot-lock option(s) {unknown}; expected some of {sorted(names)}")
        base = cls() if config is None else config
        if not isinstance(base, cls):
            raise TypeError(f"config must be a FootLockConfig, got {type(base).__name__}")
        return replace(base, **options) if options else base


@dataclass
class FootLockInfo:
    """What :func:`lock_matrices` did to one motion.

    Attributes:
        contact: (T, 2) bool, the cleaned per-foot contact (left, right).
        weight: (T, 2) float64 in [0, 1], how much of a segment's correction a frame gets (1
            where the foot is held fully; the fade weight outside and at released edges).
        changed: (T, 2) bool, frames whose leg rotations were re-solved.
        segments: per foot, the cleaned contact segments as ``(start, end)`` frame ranges (end
            exclusive), long drifting ones cut where the foot was re-planted (``max_drift``).
        target: (T, 2, 3) float64 ankle targets (world, metres) where ``changed``, else NaN.
    """

    contact: np.ndarray
    weight: np.ndarray
    changed: np.ndarray
    segments: list[list[tuple[int, int]]]
    target: np.ndarray


# --------------------------------------------------------------------------------------------
# contacts


def contact_segments(mask) -> list[tuple[int, int]]:
    """Runs of True in a (T,) boolean mask as ``(start, end)`` frame ranges, end exclusive."""
    m = np.asarray(mask, dtype=bool).reshape(-1)
    edges = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return [(int(s), int(e)) for s, e in zip(starts, ends)]


def _hysteresis(p: np.ndarray, threshold: float, hysteresis: float) -> np.ndarray:
    """(T, C) probabilities -> (T, C) bool: switch on above ``threshold + hysteresis``, off below
    ``threshold - hysteresis``, otherwise keep the last state (the first frames: ``p >= threshold``)."""
    t = p.shape[0]
    on = p > threshold + hysteresis
    off = p < threshold - hysteresis
    event = on | off
    idx = np.where(event, np.arange(t)[:, None], -1)
    last = np.maximum.accumulate(idx, axis=0)
    state = np.take_along_axis(on, np.maximum(last, 0), axis=0)
    return np.where(last >= 0, state, p >= threshold)


def clean_contacts(
    contacts,
    threshold: float = DEFAULT_THRESHOLD,
    hysteresis: float = DEFAULT_HYSTERESIS,
    min_contact_frames: int = DEFAULT_MIN_CONTACT_FRAMES,
    max_gap_frames: int = DEFAULT_MAX_GAP_FRAMES,
) -> np.ndarray:
    """Clean per-frame contact probabilities or labels into contact segments.

    Args:
        contacts: (T, C) contact probabilities or 0/1 labels (any C; values outside [0, 1], as
            de-normalised model outputs have, are fine).
        threshold, hysteresis: a channel switches on above ``threshold + hysteresis`` and off
            below ``threshold - hysteresis``.
        min_contact_frames: contact runs shorter than this (after gap filling) are dropped.
        max_gap_frames: non-contact gaps of at most this many frames between two contact runs
            are filled.

    Returns:
        (T, C) bool.
    """
    p = np.asarray(contacts, dtype=np.float64)
    if p.ndim == 1:
        p = p[:, None]
    if p.ndim != 2:
        raise ValueError(f"contacts must be (T, C), got shape {p.shape}")
    p = np.nan_to_num(p, nan=0.0)
    out = _hysteresis(p, float(threshold), float(hysteresis))
    for c in range(out.shape[1]):
        col = out[:, c]
        segs = contact_segments(col)
        for (_, e0), (s1, _) in zip(segs[:-1], segs[1:]):
            if s1 - e0 <= max_gap_frames:
                col[e0:s1] = True
        for s, e in contact_segments(col):
            if e - s < min_contact_frames:
                col[s:e] = False
    return out


# --------------------------------------------------------------------------------------------
# geometry helpers (torch float64, batched over the leading dimension)


def _unit(v: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(eps)


def _skew(v: torch.Tensor) -> torch.Tensor:
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], -1).reshape(*v.shape[:-1], 3, 3)


def _rotation_between(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """(n, 3, 3) minimal rotations taking unit vectors ``p`` (n, 3) onto unit vectors ``q``.

    ``R = I + [v]x + [v]x^2 / (1 + c)`` with ``v = p x q``, ``c = p . q``; antiparallel pairs get a
    half turn about an axis perpendicular to ``p``.
    """
    v = torch.cross(p, q, dim=-1)
    c = (p * q).sum(-1)
    k = _skew(v)
    eye = torch.eye(3, dtype=p.dtype).expand(k.shape)
    near_opposite = c < -1.0 + 1e-9
    r = eye + k + (k @ k) / (1.0 + c).clamp_min(1e-9)[:, None, None]
    if bool(near_opposite.any()):
        helper = torch.where(
            (p[:, :1].abs() < 0.9),
            torch.tensor([1.0, 0.0, 0.0], dtype=p.dtype),
            torch.tensor([0.0, 1.0, 0.0]),
        )
        axis = _unit(torch.cross(p, helper, dim=-1))
        half_turn = 2.0 * axis[:, :, None] * axis[:, None, :] - eye
        r = torch.where(near_opposite[:, None, None], half_turn, r)
    return r


def _soft_reach(
    dist: torch.Tensor, current: torch.Tensor, lo: float, hi: float, soft_reach: float
) -> torch.Tensor:
    """Hip–ankle distance the IK aims for, (n,) metres.

    ``dist`` as asked up to ``start = max(soft_reach * hi, current)`` (the leg is never softened
    below the extension it already had), then saturating smoothly (exponentially) towards the full
    length ``hi``; always inside ``(lo, hi)``."""
    d = dist.clamp_min(lo + 1e-6)
    if soft_reach < 1.0:
        start = current.clamp(min=max(soft_reach * hi, lo + 1e-6), max=hi * (1.0 - 1e-6))
        width = hi - start
        soft = start + width * (1.0 - torch.exp(-(d - start) / width))
        d = torch.where(d > start, soft, d)
    return d.clamp_max(hi * (1.0 - 1e-9))


def two_bone_ik(
    hip_pos: torch.Tensor,
    knee_pos: torch.Tensor,
    ankle_pos: torch.Tensor,
    target: torch.Tensor,
    knee_axis: torch.Tensor,
    thigh: float,
    shin: float,
    soft_reach: float = DEFAULT_SOFT_REACH,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Analytic two-bone IK in the world frame, batched over n frames.

    Args:
        hip_pos, knee_pos, ankle_pos: (n, 3) current joint positions (metres).
        target: (n, 3) wanted ankle positions.
        knee_axis: (n, 3) the knee's flexion axis in the world (the knee joint frame's x axis);
            it orients the bending plane of a (nearly) straight leg, whose knee gives no pole.
        thigh, shin: bone lengths (metres): hip–knee and knee–ankle.
        soft_reach: see :func:`foot_lock`.

    Returns:
        ``(r_thigh, r_shin)``, (n, 3, 3) world-frame rotations to apply on the left of the hip's
        and the knee's global rotations. The knee stays on the side of the hip–ankle line where it
        was (the current knee is the pole vector).
    """
    e1 = _unit(ankle_pos - hip_pos)
    kb = knee_pos - hip_pos
    perp = kb - (kb * e1).sum(-1, keepdim=True) * e1
    forward = torch.cross(e1, knee_axis, dim=-1)  # where a straight leg's knee would bend towards
    # A (nearly) straight leg gives no pole: lean on the knee's flexion axis, smoothly, and only
    # while the knee is within 0.4 mm of the hip-ankle line (elsewhere the plane is exactly kept).
    bias = 1e-3 * thigh
    lean = (1.0 - perp.norm(dim=-1, keepdim=True) / bias).clamp_min(0.0) * bias
    e2 = _unit(perp + lean * forward)
    diff = target - hip_pos
    dist = diff.norm(dim=-1)
    u = torch.where((dist > 1e-9)[:, None], diff / dist.clamp_min(1e-9)[:, None], e1)
    d = _soft_reach(dist, (ankle_pos - hip_pos).norm(dim=-1), abs(thigh - shin), thigh + shin, soft_reach)
    x1 = (thigh**2 - shin**2 + d**2) / (2.0 * d)
    h1 = (thigh**2 - x1**2).clamp_min(0.0).sqrt()
    knee_new = x1[:, None] * e1 + h1[:, None] * e2  # relative to the hip, in the current plane
    ankle_new = d[:, None] * e1
    r_plane_thigh = _rotation_between(_unit(kb), _unit(knee_new))
    r_plane_shin = _rotation_between(_unit(ankle_pos - knee_pos), _unit(ankle_new - knee_new))
    r_swing = _rotation_between(e1, u)
    return r_swing @ r_plane_thigh, r_swing @ r_plane_shin


# --------------------------------------------------------------------------------------------
# targets and blending


def _robust_mean(points: np.ndarray) -> np.ndarray:
    """(n, 3) -> (3,): the mean of the points within ``2 * MAD + 5 mm`` of the per-axis median."""
    med = np.median(points, axis=0)
    dist = np.linalg.norm(points - med, axis=-1)
    keep = dist <= 2.0 * np.median(dist) + 0.005
    return points[keep].mean(axis=0)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _fade(
    num_frames: int, segments: list[tuple[int, int]], ramp_start: np.ndarray, ramp_end: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Fade weights of the frames outside the contact segments.

    Args:
        segments: the ``(start, end)`` contact segments (end exclusive), in order.
        ramp_start, ramp_end: (S,) wanted fade lengths in frames (>= 1) before each segment's
            start and after its end: the weight reaches 0 that many frames away.

    Returns:
        ``(w_prev, i_prev, w_next, i_next)``, each (T,): the smoothstep weight of the previous
        segment's end correction and that segment's index, and the same for the next segment's
        start (index -1 where there is none). Between two segments whose fades would overlap, both
        fade over the whole gap instead and their weights sum to 1 (a cross-fade).
    """
    t = np.arange(num_frames)
    w_prev = np.zeros(num_frames)
    w_next = np.zeros(num_frames)
    i_prev = np.full(num_frames, -1)
    i_next = np.full(num_frames, -1)
    for k in range(len(segments) + 1):
        left_end = segments[k - 1][1] if k > 0 else None  # exclusive end of the previous segment
        right_start = segments[k][0] if k < len(segments) else None
        lo = left_end if left_end is not None else 0
        hi = right_start if right_start is not None else num_frames
        if hi <= lo:
            continue
        r_prev = float(ramp_end[k - 1]) if left_end is not None else 0.0
        r_next = float(ramp_start[k]) if right_start is not None else 0.0
        if left_end is not None and right_start is not None and r_prev + r_next > hi - lo + 2:
            r_prev = r_next = hi - lo + 1.0  # overlapping fades: cross-fade over the gap
        tt = t[lo:hi]
        if left_end is not None:
            w_prev[lo:hi] = _smoothstep(1.0 - (tt - (left_end - 1)) / r_prev)
            i_prev[lo:hi] = k - 1
        if right_start is not None:
            w_next[lo:hi] = _smoothstep(1.0 - (right_start - tt) / r_next)
            i_next[lo:hi] = k
    return w_prev, i_prev, w_next, i_next


def split_drifting(
    segments: list[tuple[int, int]], ankle: np.ndarray, toe: np.ndarray, max_drift: float, min_frames: int
) -> list[tuple[int, int]]:
    """Contact segments cut where the foot has drifted away from where its hold began.

    Args:
        segments: ``(start, end)`` contact segments (end exclusive), in order.
        ankle, toe: (T, 3) world positions of the foot's ankle and toe (metres, y-up).
        max_drift: a segment is cut at the first frame where both the ankle and the toe are
            farther than this (metres, horizontally) from their positions at the (sub-)segment's
            first frame; a pivot on the heel or the toe keeps one of them put and is not cut.
        min_frames: no piece shorter than this is cut off.

    Returns:
        The segments, long drifting ones cut into consecutive pieces (touching: the lock then
        moves the foot from one anchor to the next like the gap between two contacts).
    """
    flat = (np.asarray(ankle)[:, [0, 2]], np.asarray(toe)[:, [0, 2]])
    out = []
    for s, e in segments:
        start = s
        while e - start >= 2 * min_frames:  # room for two pieces
            lo, hi = start + min_frames, e - min_frames + 1  # the frames a cut may fall on
            far = np.ones(hi - lo, dtype=bool)
            for p in flat:  # both the ankle and the toe have drifted
                far &= np.linalg.norm(p[lo:hi] - p[start], axis=-1) > max_drift
            if not far.any():
                break
            cut = lo + int(np.argmax(far))
            out.append((start, cut))
            start = cut
        out.append((start, e))
    return out


def _release_edges(
    segments: list[tuple[int, int]], delta: np.ndarray, turn: np.ndarray, max_speed: float
) -> list[tuple[int, int]]:
    """The segments over which a foot is held fully: ``segments`` shortened at the edges that face
    a nearby segment whose correction differs too much for a cross-fade over the gap alone.

    Args:
        segments: contact segments ``(start, end)``, end exclusive, in order.
        delta: (T, 3) ankle corrections (metres) inside the segments.
        turn: (T,) toe displacement (metres) of the heading correction inside the segments.
        max_speed: metres per frame the cross-fade may move the foot.

    Returns:
        The shortened segments (each keeps at least half of its frames).
    """
    held = list(segments)
    for k in range(len(held) - 1):
        (sa, ea), (sb, eb) = held[k], held[k + 1]
        gap = sb - ea
        jump = np.linalg.norm(delta[sb] - delta[ea - 1]) + abs(turn[sb] - turn[ea - 1])
        need = int(np.ceil(1.5 * jump / max_speed)) + 1  # fade length, frames
        if need <= gap + 1:
            continue
        m = int(np.ceil((need - gap - 1) / 2))
        held[k] = (sa, ea - min(m, (ea - sa) // 2))
        held[k + 1] = (sb + min(m, (eb - sb) // 2), eb)
    return [(s, e) for s, e in held if e > s]


def _heading(rot: np.ndarray, toe_offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame the heading (radians about +y, 0 = +z) of the ankle-to-toe direction under the
    rotations ``rot`` (T, 3, 3), and that direction's horizontal length (metres)."""
    v = np.einsum("tij,j->ti", rot, toe_offset)
    return np.arctan2(v[:, 0], v[:, 2]), np.hypot(v[:, 0], v[:, 2])


def _rot_y(angle: np.ndarray) -> np.ndarray:
    """(T,) radians -> (T, 3, 3) rotations about the world's vertical (+y) axis."""
    c, s = np.cos(angle), np.sin(angle)
    o, i = np.zeros_like(angle), np.ones_like(angle)
    return np.stack([c, o, s, o, i, o, -s, o, c], -1).reshape(-1, 3, 3)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _segment_corrections(
    ankle: np.ndarray, foot_rot: np.ndarray, toe_offset: np.ndarray, probs: np.ndarray, clean: np.ndarray,
    segments: list[tuple[int, int]], alpha: np.ndarray, floor: float | None, lock_heading: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Inside each contact segment: the ankle correction ``delta (T, 3)`` that holds the foot
    (pivoting between heel and toe by ``alpha``), the heading correction ``dpsi (T,)`` and the
    toe's lever arm ``(T,)``; zero outside the segments."""
    num_frames = ankle.shape[0]
    # Inside the segments: the heading correction first (the toe pivot uses the corrected foot).
    dpsi = np.zeros(num_frames)
    lever = np.zeros(num_frames)
    if lock_heading:
        psi, lever = _heading(foot_rot, toe_offset)
        for s, e in segments:
            w = lever[s:e] + 1e-9
            mean = np.arctan2((w * np.sin(psi[s:e])).sum(), (w * np.cos(psi[s:e])).sum())
            dpsi[s:e] = _wrap(mean - psi[s:e])
    rot_in = np.where((dpsi != 0.0)[:, None, None], _rot_y(dpsi) @ foot_rot, foot_rot)
    toe_from_ankle = np.einsum("tij,j->ti", rot_in, toe_offset)  # (T, 3)
    delta = np.zeros((num_frames, 3))
    for s, e in segments:
        sl = slice(s, e)
        a_frames = clean[sl, 0]
        flat = a_frames if a_frames.any() else np.ones(e - s, dtype=bool)  # the heel is down
        anchor_a = _robust_mean(ankle[sl][flat])
        if floor is not None:
            anchor_a[1] = max(anchor_a[1], floor)
        tgt = np.broadcast_to(anchor_a, (e - s, 3))
        if probs.shape[1] == 2:
            # The toe's anchor is where the toe is while the heel is down (the same rigid foot),
            # so moving between ankle and toe pivot never moves a foot that does not rotate.
            anchor_t = anchor_a + _robust_mean(toe_from_ankle[sl][flat])
            if floor is not None:
                anchor_t[1] = max(anchor_t[1], floor)
            al = alpha[sl, None]
            tgt = al * anchor_a + (1.0 - al) * (anchor_t - toe_from_ankle[sl])
        tgt = np.array(tgt)
        if floor is not None:
            tgt[:, 1] = np.maximum(tgt[:, 1], floor)
        delta[sl] = tgt - ankle[sl]

    return delta, dpsi, lever


def _foot_targets(
    ankle: np.ndarray,
    foot_rot: np.ndarray,
    toe_offset: np.ndarray,
    probs: np.ndarray,
    clean: np.ndarray,
    blend: int,
    max_speed: float,
    floor: float | None,
    lock_heading: bool,
    max_drift: float | None = None,
    min_frames: int = DEFAULT_MIN_CONTACT_FRAMES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """One foot's ankle targets and foot orientations.

    Args:
        ankle: (T, 3) world positions (metres); foot_rot: (T, 3, 3) the ankle's global
        rotation; toe_offset: (3,) the toe's offset in the ankle frame.
        probs: (T, 2) raw (ankle, toe) contact values, or (T, 1) ankle only.
        clean: (T, 2) or (T, 1) cleaned contacts of the same channels.
        blend, max_speed: the fades last at least ``blend`` frames, longer where the correction
            would otherwise move the foot more than ``max_speed`` metres per frame.
        lock_heading: hold the foot's heading (yaw) at the segment's mean during a contact.
        max_drift, min_frames: contacts over which the foot drifts are cut (:func:`split_drifting`).

    Returns:
        (target (T, 3), foot rotation (T, 3, 3), changed (T,) bool, weight (T,), segments).
    """
    num_frames = ankle.shape[0]
    contact = clean.any(axis=1)
    segments = contact_segments(contact)
    if max_drift is not None and segments:
        toe = ankle + np.einsum("tij,j->ti", foot_rot, toe_offset)
        segments = split_drifting(segments, ankle, toe, max_drift, min_frames)
    target = ankle.copy()
    weight = np.zeros(num_frames)
    if not segments:
        return target, foot_rot, np.zeros(num_frames, dtype=bool), weight, segments
    if probs.shape[1] == 2:
        pa, pt = np.clip(probs[:, 0], 0.0, 1.0), np.clip(probs[:, 1], 0.0, 1.0)
        tot = pa + pt
        alpha = np.where(tot > 1e-6, pa / np.maximum(tot, 1e-6), 0.5)
        alpha = np.convolve(np.pad(alpha, 2, mode="edge"), _ALPHA_KERNEL, mode="valid")
    else:
        alpha = np.ones(num_frames)
    delta, dpsi, lever = _segment_corrections(ankle, foot_rot, toe_offset, probs, clean, segments, alpha, floor,
                                              lock_heading)  # fmt: skip

    # Outside: fade the edge corrections out, slowly enough that the foot (ankle and toe) moves
    # at most ``max_speed`` metres per frame faster than it did (a smoothstep's steepest slope
    # is 1.5 / length). Where two contacts of this foot are too close for the cross-fade between
    # their corrections to be that slow, the lock is released over the segments' inner edges.
    size = np.linalg.norm(delta, axis=-1) + lever * np.abs(dpsi)
    held = _release_edges(segments, delta, dpsi * lever, max_speed)
    starts = np.array([s for s, _ in held])
    ends = np.array([e - 1 for _, e in held])
    inside = np.zeros(num_frames, dtype=bool)
    for s, e in held:
        inside[s:e] = True
    weight[inside] = 1.0
    outside = ~inside
    ramps = np.maximum(blend + 1.0, np.ceil(1.5 * size / max_speed) + 1.0)
    w_prev, i_prev, w_next, i_next = _fade(num_frames, held, ramps[starts], ramps[ends])

    def fade_out(values: np.ndarray) -> None:
        """Fill the frames outside the segments with the fading edge values (in place)."""
        shape = (-1,) + (1,) * (values.ndim - 1)
        prev = np.where((i_prev >= 0).reshape(shape), values[ends[np.maximum(i_prev, 0)]], 0.0)
        nxt = np.where((i_next >= 0).reshape(shape), values[starts[np.maximum(i_next, 0)]], 0.0)
        values[outside] = (w_prev.reshape(shape) * prev + w_next.reshape(shape) * nxt)[outside]

    fade_out(delta)
    if lock_heading:
        fade_out(dpsi)
        foot_rot = np.where((dpsi != 0.0)[:, None, None], _rot_y(dpsi) @ foot_rot, foot_rot)
    weight[outside] = np.maximum(w_prev, w_next)[outside]
    changed = inside | (weight > 0.0)
    target[changed] = ankle[changed] + delta[changed]
    if floor is not None:
        # Never push an ankle that was above the floor below it (the fades mix two targets).
        low = changed & (target[:, 1] < floor) & (ankle[:, 1] >= floor)
        target[low, 1] = floor
    return target, foot_rot, changed, weight, segments


# --------------------------------------------------------------------------------------------
# the lock


def kinematic_contacts(
    joints,
    floor_height: float | None = 0.0,
    ankle_height: float = DEFAULT_KINEMATIC_ANKLE_HEIGHT,
    toe_height: float = DEFAULT_KINEMATIC_TOE_HEIGHT,
) -> np.ndarray:
    """Feet planted by their own motion: (T, 24, 3) joints (metres, y-up, 30 fps) -> (T, 4) bool
    for l_ankle, r_ankle, l_foot (toe), r_foot.

    A foot joint is planted at frame t when it moves less than the features' contact threshold
    (:data:`justlmd.lmd_dataset.core.motion.CONTACT_THRESHOLD`, EDGE's rule) from t to t + 1 *and*
    is within ``ankle_height`` / ``toe_height`` metres of the floor (``floor_height``; None: the
    joint's lowest point in the clip), so a foot that slows down in the air is not held there.
    The last frame repeats the previous frame's speed.
    """
    from .motion import CONTACT_THRESHOLD, foot_contacts  # motion imports this module's neighbours

    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints must be (T, {NUM_JOINTS}, 3), got shape {j.shape}")
    slow = np.asarray(foot_contacts(j, threshold=CONTACT_THRESHOLD)) > 0.5
    y = j[:, [LEGS[0][2], LEGS[1][2], LEGS[0][3], LEGS[1][3]], 1]
    floor = y.min(axis=0) if floor_height is None else float(floor_height)
    limit = np.array([ankle_height, ankle_height, toe_height, toe_height])
    return slow & (y - floor < limit)


def _as_channels(kinematic: np.ndarray, num_channels: int) -> np.ndarray:
    """(T, 4) kinematic contacts -> the given contacts' layout: (T, 4), or (T, 2) ankle or toe."""
    return kinematic[:, :2] | kinematic[:, 2:] if num_channels == 2 else kinematic


def _per_foot_channels(contacts: np.ndarray) -> list[np.ndarray]:
    """(T, 4) [l_ankle, r_ankle, l_toe, r_toe] or (T, 2) [left, right] -> per foot (T, 2) or (T, 1)."""
    if contacts.shape[1] == 4:
        return [contacts[:, [0, 2]], contacts[:, [1, 3]]]
    if contacts.shape[1] == 2:
        return [contacts[:, [0]], contacts[:, [1]]]
    raise ValueError(f"contacts must be (T, 4) or (T, 2), got shape {contacts.shape}")


def lock_matrices(
    rotations: torch.Tensor, trans: torch.Tensor, contacts, config: FootLockConfig | None = None, **options
) -> tuple[torch.Tensor, FootLockInfo]:
    """The lock on local rotation matrices of one motion (see :func:`foot_lock` for the settings).

    Args:
        rotations: (T, 24, 3, 3) local joint rotations (joint 0 = global orientation).
        trans: (T, 3) pelvis world positions, metres.
        contacts: (T, 4) or (T, 2) contact probabilities / labels.
        config, options: a :class:`FootLockConfig` and / or its fields as keywords.

    Returns:
        ``(new_rotations, info)``: (T, 24, 3, 3) in the input's dtype, only joints 1, 2, 4, 5, 7,
        8 of the frames in ``info.changed`` differ (the others are the input's values exactly);
        and a :class:`FootLockInfo`.
    """
    if rotations.ndim != 4 or rotations.shape[1:] != (NUM_JOINTS, 3, 3):
        raise ValueError(f"rotations must be (T, 24, 3, 3), got {tuple(rotations.shape)}")
    num_frames = rotations.shape[0]
    if trans.shape != (num_frames, 3):
        raise ValueError(f"trans must be ({num_frames}, 3), got {tuple(trans.shape)}")
    c = contacts.detach().cpu().numpy() if isinstance(contacts, torch.Tensor) else np.asarray(contacts)
    c = np.asarray(c, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] != num_frames or c.shape[1] not in (2, 4):
        raise ValueError(f"contacts must be ({num_frames}, 4) or ({num_frames}, 2), got shape {c.shape}")
    cfg = FootLockConfig.resolve(config, **options)
    rot = rotations.detach().to("cpu", torch.float64)
    tr = trans.detach().to("cpu", torch.float64)
    joints = forward_kinematics(rot, tr)
    kinematic = _as_channels(_kinematic(joints, cfg), c.shape[1]) if cfg.kinematic_contacts else None
    return _solve_lock(rotations, rot, tr, joints, c, cfg, kinematic)


def _kinematic(joints: torch.Tensor, cfg: FootLockConfig) -> np.ndarray:
    return kinematic_contacts(
        joints.numpy(), cfg.floor_height, cfg.kinematic_ankle_height, cfg.kinematic_toe_height
    )


def _solve_lock(
    rotations: torch.Tensor,
    rot: torch.Tensor,
    tr: torch.Tensor,
    joints: torch.Tensor,
    c: np.ndarray,
    cfg: FootLockConfig,
    kinematic: np.ndarray | None = None,
) -> tuple[torch.Tensor, FootLockInfo]:
    """The lock itself: ``rot`` / ``tr`` / ``joints`` the float64 CPU copies of the motion
    and its forward kinematics, ``c`` the (T, 4) or (T, 2) contact values to clean and hold,
    ``kinematic`` the same layout of :func:`kinematic_contacts` to hold as well (or None)."""
    num_frames = rotations.shape[0]
    device, dtype = rotations.device, rotations.dtype
    per_foot = _per_foot_channels(c)
    clean = [
        clean_contacts(p, cfg.threshold, cfg.hysteresis, cfg.min_contact_frames, cfg.max_gap_frames)
        for p in per_foot
    ]
    if kinematic is not None:
        # Kinematic contacts join the model's, but their breaks are never bridged: a foot that
        # leaves the floor for one or two frames (a tap, a quick step) is really up then.
        kin = _per_foot_channels(kinematic.astype(np.float64))
        clean = [cl | clean_contacts(k, 0.5, 0.0, cfg.min_contact_frames, 0) for cl, k in zip(clean, kin)]
        per_foot = [np.maximum(p, k) for p, k in zip(per_foot, kin)]  # the ankle/toe mix sees them too

    info = FootLockInfo(
        contact=np.stack([cl.any(axis=1) for cl in clean], 1),
        weight=np.zeros((num_frames, 2)),
        changed=np.zeros((num_frames, 2), dtype=bool),
        segments=[[], []],
        target=np.full((num_frames, 2, 3), np.nan),
    )
    out = rotations.clone()
    if not info.contact.any():
        return out, info

    glob = global_rotations(rot)
    glob_np, joints_np = glob.numpy(), joints.numpy()
    new_local = {}
    for side, (hip, knee, ankle, toe) in enumerate(LEGS):
        target, foot_rot, changed, weight, segments = _foot_targets(
            joints_np[:, ankle],
            glob_np[:, ankle],
            REST_OFFSETS[toe],
            per_foot[side],
            clean[side],
            cfg.blend_frames,
            cfg.max_blend_speed,
            cfg.floor_height,
            cfg.lock_heading,
            cfg.max_drift,
            cfg.min_contact_frames,
        )
        info.weight[:, side] = weight
        info.changed[:, side] = changed
        info.segments[side] = segments
        if not changed.any():
            continue
        info.target[changed, side] = target[changed]
        idx = torch.as_tensor(np.flatnonzero(changed))
        r_thigh, r_shin = two_bone_ik(
            joints[idx, hip],
            joints[idx, knee],
            joints[idx, ankle],
            torch.as_tensor(target[changed]),
            glob[idx, knee][:, :, 0],
            float(np.linalg.norm(REST_OFFSETS[knee])),
            float(np.linalg.norm(REST_OFFSETS[ankle])),
            cfg.soft_reach,
        )
        g_hip = r_thigh @ glob[idx, hip]
        g_knee = r_shin @ glob[idx, knee]
        g_pelvis = glob[idx, 0]
        new_local[hip] = (idx, g_pelvis.transpose(-1, -2) @ g_hip)
        new_local[knee] = (idx, g_hip.transpose(-1, -2) @ g_knee)
        g_foot = torch.as_tensor(foot_rot[changed])  # the original orientation, heading held
        new_local[ankle] = (idx, g_knee.transpose(-1, -2) @ g_foot)
    for j, (idx, mats) in new_local.items():
        out[idx.to(device), j] = mats.to(device, dtype)
    return out, info


def _to_torch(x) -> tuple[torch.Tensor, bool]:
    if isinstance(x, torch.Tensor):
        return x, False
    return torch.as_tensor(np.asarray(x)), True


def _leading_batches(shape: torch.Size, tail: int) -> list[tuple[int, ...]]:
    return list(np.ndindex(*shape[: len(shape) - tail]))


def foot_lock(
    poses, trans, contacts, config: FootLockConfig | None = None, *, return_info: bool = False, **options
):
    """Lock each foot in contact to a fixed world position (see the module docstring).

    Args:
        poses: (..., T, 72) SMPL axis-angle (radians), joint 0 = global orientation, y-up world.
        trans: (..., T, 3) pelvis world positions, metres (unchanged by the lock).
        contacts: (..., T, 4) contact probabilities or 0/1 labels for l_ankle, r_ankle, l_foot,
            r_foot (the first 4 feature channels, de-normalised), or (..., T, 2) for left, right.
        config: a :class:`FootLockConfig` (default: the defaults); its fields may also be given
            as keywords (``blend_frames=8``), which override the config's:
        threshold, hysteresis: contact on above ``threshold + hysteresis``, off below
            ``threshold - hysteresis``.
        min_contact_frames: shorter contact segments are ignored (frames at 30 fps).
        max_gap_frames: shorter breaks inside a contact are bridged.
        blend_frames: frames over which the correction fades in before and out after a segment
            (at least; see ``max_blend_speed``).
        max_blend_speed: the most a fade may add to the foot's speed, metres per frame: a large
            correction fades over ``ceil(1.5 * |correction| / max_blend_speed)`` frames instead
            (a smoothstep's steepest slope is 1.5 / length). Between two contacts of the same
            foot that are too close for two fades, the corrections cross-fade over the gap.
        floor_height: the floor's y (metres); ankle targets never go below it (None: no floor).
        soft_reach: fraction of the full leg length (hip–knee + knee–ankle): a target farther from
            the hip than this and than the leg's current extension is approached softly (the
            hip–ankle distance saturates exponentially towards full extension instead of
            snapping the knee straight); 1.0: a hard clamp at full extension.
        lock_heading: also hold each planted foot's heading (its yaw about the vertical) at the
            segment's mean, faded in and out like the position, so the toe does not swing
            around a locked ankle; False keeps the foot's original global orientation exactly.
        kinematic_contacts: also hold a foot joint where the motion plants it itself
            (:func:`kinematic_contacts`) as well; False uses ``contacts`` only.
        kinematic_ankle_height, kinematic_toe_height: how far above the floor (metres) an ankle /
            toe may be and still be planted kinematically.
        max_drift: metres; a contact over which the foot's ankle and toe both drift farther than
            this from where the hold began is re-planted there (:func:`split_drifting`); None:
            one anchor per contact segment, however far the foot creeps.
        return_info: also return the :class:`FootLockInfo` (a list of them for batched input).

    Returns:
        ``(poses, trans)`` of the same kind (numpy or torch), shapes and dtype as the input;
        ``(poses, trans, info)`` with ``return_info``. Frames away from every contact are
        returned unchanged, bit for bit; so is a motion without contacts.
    """
    p, was_np = _to_torch(poses)
    t, _ = _to_torch(trans)
    if p.shape[-1] != NUM_JOINTS * 3:
        raise ValueError(f"poses must be (..., T, 72), got {tuple(p.shape)}")
    if t.shape != p.shape[:-1] + (3,):
        raise ValueError(f"trans must be {tuple(p.shape[:-1]) + (3,)}, got {tuple(t.shape)}")
    cfg = FootLockConfig.resolve(config, **options)  # checked once, before any work
    c = contacts.detach().cpu().numpy() if isinstance(contacts, torch.Tensor) else np.asarray(contacts)
    if c.shape[:-1] != tuple(p.shape[:-1]):
        raise ValueError(f"contacts must be {tuple(p.shape[:-1])} + (4,) or (2,), got {c.shape}")
    out = p.clone()
    infos = []
    for b in _leading_batches(p.shape, 2):
        pb = p[b]
        mats = axis_angle_to_matrix(pb.to(torch.float64).reshape(-1, NUM_JOINTS, 3))
        new, info = lock_matrices(mats, t[b].to(torch.float64), c[b], cfg)
        infos.append(info)
        view = out[b]
        for side, leg in enumerate(LEGS):  # only the re-solved legs of the re-solved frames
            rows = torch.as_tensor(np.flatnonzero(info.changed[:, side]), device=pb.device)
            for j in leg[:3]:
                view[rows, 3 * j : 3 * j + 3] = matrix_to_axis_angle(new[rows, j]).to(view.dtype)
    result = (out.numpy() if was_np else out, t.numpy().copy() if was_np else t.clone())
    if return_info:
        return (*result, infos[0] if p.ndim == 2 else infos)
    return result


def lock_features(features, config: FootLockConfig | None = None, *, return_info: bool = False, **options):
    """:func:`foot_lock` on 151-d motion features (..., T, 151), using their own contact channels
    (and, with the default ``kinematic_contacts``, where their feet are planted kinematically).

    The root (4:7) and the contact channels (0:4) are kept; the 6-D rotations of hips, knees and
    ankles are replaced on the frames the lock changes (the first two columns of the new local
    rotation matrices), every other value is returned bit for bit. ``config`` / ``options``: the
    :class:`FootLockConfig`, as in :func:`foot_lock`. Returns the same kind (numpy / torch), shape and dtype.
    """
    from .motion import CONTACT_SLICE, MOTION_DIM, ROOT_SLICE, ROT_SLICE

    f, was_np = _to_torch(features)
    if f.shape[-1] != MOTION_DIM:
        raise ValueError(f"features must be (..., T, {MOTION_DIM}), got {tuple(f.shape)}")
    cfg = FootLockConfig.resolve(config, **options)
    out = f.clone()
    infos = []
    for b in _leading_batches(f.shape, 2):
        fb = f[b].detach()
        mats = rot6d_to_matrix(fb[:, ROT_SLICE].to(torch.float64).reshape(-1, NUM_JOINTS, 6))
        new, info = lock_matrices(mats, fb[:, ROOT_SLICE].to(torch.float64), fb[:, CONTACT_SLICE], cfg)
        infos.append(info)
        view = out[b]
        for side, leg in enumerate(LEGS):  # only the re-solved legs of the re-solved frames
            rows = torch.as_tensor(np.flatnonzero(info.changed[:, side]), device=fb.device)
            for j in leg[:3]:
                view[rows, 7 + 6 * j : 13 + 6 * j] = matrix_to_rot6d(new[rows, j]).to(view.dtype)
    result = out.numpy() if was_np else out
    if return_info:
        return result, (infos[0] if f.ndim == 2 else infos)
    return result


__all__ = [
    "FootLockInfo",
    "clean_contacts",
    "contact_segments",
    "foot_lock",
    "kinematic_contacts",
    "lock_features",
    "lock_matrices",
    "split_drifting",
    "two_bone_ik",
]
