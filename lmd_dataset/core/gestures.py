"""Gesture detectors on joint positions (the lyric-gesture accuracy built on them is
:func:`justlmd.lmd_dataset.core.metrics.lyric_gesture_accuracy`).

Every detector reads joint positions ``(T, 24, 3)`` (metres, y-up) and gives a per-frame score in
[0, 1]. Positions are first expressed in the dancer's **body frame**: origin at the midpoint of
the shoulders, ``x`` = the dancer's left (from the hips and shoulders, made horizontal), ``y`` =
up, ``z`` = forward (``x`` cross ``y``). So the scores do not depend on where the dancer stands or
which way they face, and knee bends do not move the thresholds. Thresholds are in metres for the
SMPL mean body (shoulder width 0.39 m, shoulder-to-wrist 0.52 m) and deliberately loose: they
sit roughly half-way between the gesture's pose and every other pose, so they also work on the
noisier output of a model, not just on the generator's clean motion.

Each score is a product of soft "ramps" (0 below ``lo``, 1 above ``hi``, linear between), e.g.
``ramp(v, 0.10, 0.20)``. Per-frame features (``L``/``R`` = left/right wrist, ``.x/.y/.z`` its
body-frame coordinates, ``head`` the head joint's height over the shoulders, about 0.14 m; the
whole-body features are described in :func:`body_frame_features`: ``lift_L``/``lift_R`` each
foot's height over the floor, ``hips`` the pelvis's height over the floor, ``lean`` the
shoulders' forward offset from the pelvis, ``yaw`` the heading, ``twist`` shoulders vs hips):

=====  ==========================================================================================
up     both wrists above the head: ``min(L.y, R.y) - head`` from 0.04 to 0.16 m (the gesture
       gives about 0.3 m; the base dance's arms stay below -0.05 m)
down   bent forward and reaching low: the shoulders less than 0.44 .. 0.37 m above the pelvis
       (0.48 m upright, about 0.3 m in the gesture) and both wrists 0.06 .. 0.14 m below it
clap   the wrists meet in front of the chest: the smallest wrist distance within +-0.3 s below
       0.28 .. 0.18 m (about 0.05 m in the gesture), both wrists between 0.45 m below and 0.15 m
       above the shoulders, at least 0.12 .. 0.20 m in front, and not crossed (see no)
wave   one wrist well above the head (``y - head`` 0.10 .. 0.20 m), the other below the
       shoulders (``y`` -0.10 .. -0.20 m)
point  one wrist far forward (``z`` 0.34 .. 0.43 m) at shoulder height (``|y - 0.05|`` below
       0.22 .. 0.15 m), the other wrist low (``y`` -0.10 .. -0.20 m)
no     forearms crossed: each wrist past the midline on the other side (``L.x`` and ``-R.x``
       below 0 .. -0.07 m), in front (``z`` 0.05 .. 0.12 m), near chest height
fly    both wrists far out to their own side: ``L.x``, ``-R.x`` above 0.48 .. 0.58 m, at
       shoulder height +- 0.25 .. 0.35 m
left   the left wrist far out (as for fly) and the right one not (``-R.x`` below 0.50 .. 0.40 m)
right  the mirror image: the right wrist far out, the left one not (``L.x`` below 0.50 .. 0.40 m)
jump   both feet off the floor: ``min(lift_L, lift_R)``, its maximum within +-0.4 s, from 0.06
       to 0.10 m (the gesture jumps 0.13 m every beat or every other beat; the base dance's
       hops stay below 0.045 m, steps keep one foot down)
turn   spinning: the heading's change over +-0.4 s, from 55 to 80 deg/s (the gesture turns a
       quarter per step: 94-300 deg/s at 70-200 BPM; base-dance turns stay below 45 deg/s, and
       the twists of the other moves below 25 deg/s)
drop   a deep squat: ``hips`` below 0.68 .. 0.60 m (about 0.83 m standing, about 0.57 m in the
       gesture; the base dance's knee bends stay above 0.75 m)
step   high knees: each foot's maximum ``lift`` within +-0.9 s above 0.14 .. 0.19 m, the smaller
       of the two (the gesture lifts each ankle 0.26 m in turn, about 0.21 m for the lower of
       ankle and toe; base-dance steps, kicks and knee lifts stay below 0.11 m, and so do jumps,
       which lift both feet together)
shake  a shimmy: the RMS over +-0.25 s of the second difference of ``twist`` from 4 to 7 deg
       per frame^2 (about 11 in the gesture's ~6 Hz twist of +-13 deg; beat-rate twists of the
       base dance give below 0.5)
stop   both hands pushed forward at shoulder height, apart: ``min(L.z, R.z)`` 0.30 .. 0.38 m,
       ``max(|L.y|, |R.y|)`` below 0.20 .. 0.12 m, wrist distance above 0.24 .. 0.30 m (clap
       needs them together, point needs the other hand low)
heart  both wrists on the heart: their larger distance to the point (0.08, -0.16, 0.11) m (left
       chest) below 0.16 .. 0.10 m (clap needs the wrists 0.12 m or more in front)
back   leaning back: ``lean`` below -0.075 .. -0.11 m (the base dance stays above -0.05 m, the
       "up" gesture's slight lean back above -0.07 m; the gesture gives about -0.15 m)
=====  ==========================================================================================

Whole-body features read the floor from the clip itself (a low percentile of the foot heights,
see :func:`body_frame_features`), so they work on ungrounded output too, as long as the feet are
on the floor for most of the clip.

A gesture is **present** on a segment of frames when its score is above 0.5 on at least
``PRESENCE`` (60 %) of them. :func:`detect_gesture` returns the present gesture with the most
such frames (or None); :func:`lyric_gesture_accuracy` counts a keyword line as correct when the
called-for gesture is present and no other gesture is.
"""

from __future__ import annotations

import numpy as np

from .keywords import KEYWORDS, keyword_of

__all__ = [
    "KEYWORDS",
    "PRESENCE",
    "body_frame_features",
    "gesture_scores",
    "detect_gesture",
    "gesture_presence",
    "keyword_of",
]

SHAKE_LO, SHAKE_HI = 4.0, 7.0  # shake: RMS second difference of the twist, deg per frame^2
PRESENCE = 0.6  # share of a segment's frames on which a gesture must score > 0.5

_L_HIP, _R_HIP, _HEAD, _L_SH, _R_SH, _L_WR, _R_WR = 1, 2, 15, 16, 17, 20, 21
_L_ANKLE, _R_ANKLE, _L_TOE, _R_TOE = 7, 8, 10, 11
FLOOR_PERCENTILE = 10.0  # the floor: this percentile of the ankle (toe) heights over the clip
HEART = np.array([0.08, -0.16, 0.11])  # the heart point, body frame (left chest), metres


def _ramp(v: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """0 at ``lo``, 1 at ``hi`` (either order), linear between."""
    return np.clip((v - lo) / (hi - lo), 0.0, 1.0)


def _check_joints(joints) -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (24, 3):
        raise ValueError(f"joints must have shape (T, 24, 3) (metres, y-up), got {j.shape}")
    if not np.isfinite(j).all():
        bad = int(np.where(~np.isfinite(j).all(axis=(1, 2)))[0][0])
        raise ValueError(f"joints are not finite (NaN or inf) at frame {bad}")
    return j


def _horizontal_angle(v: np.ndarray) -> np.ndarray:
    """Angle (radians) of the horizontal part of vectors (T, 3) about the vertical axis."""
    return np.arctan2(v[:, 2], v[:, 0])


def body_frame_features(joints) -> dict[str, np.ndarray]:
    """Wrists, head and whole-body features in the body frame.

    Returns (all metres unless said otherwise):

    * ``"L"``, ``"R"`` (T, 3): wrist coordinates (x left, y up, z forward) from the shoulder
      midpoint; ``"head"`` (T,): the head joint's height over the shoulders (about 0.14 m);
      ``"pelvis"`` (T,): the pelvis's height relative to the shoulders (about -0.48 m upright);
    * ``"lean"`` (T,): how far the shoulder midpoint is in front of the pelvis, horizontally
      along the body's forward axis (negative = leaning back);
    * ``"yaw"`` (T,): the body's heading about the vertical (radians, unwrapped over time);
    * ``"twist"`` (T,): the shoulder line's angle against the hip line about the vertical
      (radians, wrapped to -pi..pi);
    * ``"lift_L"``, ``"lift_R"`` (T,): how high each foot is off the floor, the smaller of its
      ankle's and toe's heights over the floor (each floor = the ``FLOOR_PERCENTILE``-th
      percentile of both feet's ankle, resp. toe, heights over the clip);
    * ``"hips"`` (T,): the pelvis's height over the ankles' floor (about 0.8 m standing).
    """
    j = _check_joints(joints)
    hip_line = j[:, _L_HIP] - j[:, _R_HIP]
    sh_line = j[:, _L_SH] - j[:, _R_SH]
    lat = hip_line + sh_line
    lat[:, 1] = 0.0
    norm = np.linalg.norm(lat, axis=-1, keepdims=True)
    lat = np.where(norm > 1e-6, lat / np.maximum(norm, 1e-9), np.array([1.0, 0.0, 0.0]))
    up = np.array([0.0, 1.0, 0.0])
    fwd = np.cross(lat, up)
    origin = 0.5 * (j[:, _L_SH] + j[:, _R_SH])

    def local(p: np.ndarray) -> np.ndarray:
        d = p - origin
        return np.stack([(d * lat).sum(-1), d[:, 1], (d * fwd).sum(-1)], -1)

    twist = np.angle(np.exp(1j * (_horizontal_angle(sh_line) - _horizontal_angle(hip_line))))
    ankles, toes = j[:, [_L_ANKLE, _R_ANKLE], 1], j[:, [_L_TOE, _R_TOE], 1]
    floor_a = float(np.percentile(ankles, FLOOR_PERCENTILE))
    floor_t = float(np.percentile(toes, FLOOR_PERCENTILE))
    lift = np.minimum(ankles - floor_a, toes - floor_t)
    return {
        "L": local(j[:, _L_WR]),
        "R": local(j[:, _R_WR]),
        "head": j[:, _HEAD, 1] - origin[:, 1],
        "pelvis": j[:, 0, 1] - origin[:, 1],
        "lean": ((origin - j[:, 0]) * fwd).sum(-1),
        "yaw": np.unwrap(-_horizontal_angle(lat)),
        "twist": twist,
        "lift_L": lift[:, 0],
        "lift_R": lift[:, 1],
        "hips": j[:, 0, 1] - floor_a,
    }


def _window_min(x: np.ndarray, half: int) -> np.ndarray:
    from scipy.ndimage import minimum_filter1d

    return minimum_filter1d(x, size=2 * half + 1, mode="nearest")


def _window_max(x: np.ndarray, half: int) -> np.ndarray:
    from scipy.ndimage import maximum_filter1d

    return maximum_filter1d(x, size=2 * half + 1, mode="nearest")


def _window_rms(x: np.ndarray, half: int) -> np.ndarray:
    from scipy.ndimage import uniform_filter1d

    return np.sqrt(np.maximum(uniform_filter1d(x * x, size=2 * half + 1, mode="nearest"), 0.0))


def _frames(seconds: float, fps: float) -> int:
    return max(1, int(round(seconds * fps)))


def gesture_scores(joints, fps: float = 30.0) -> dict[str, np.ndarray]:
    """Per-frame score in [0, 1] of every gesture: ``{keyword: (T,)}`` (see the module table)."""
    f = body_frame_features(joints)
    L, R, head, pelvis = f["L"], f["R"], f["head"], f["pelvis"]
    n = len(L)
    out: dict[str, np.ndarray] = {}
    out["up"] = _ramp(np.minimum(L[:, 1], R[:, 1]) - head, 0.04, 0.16)
    # Bent forward: the shoulders sink toward the pelvis (0.48 m above it upright) and both
    # wrists hang well below the pelvis (hanging arms of an upright dancer end near its height).
    bent = _ramp(pelvis, -0.44, -0.37)
    low = _ramp(pelvis - np.maximum(L[:, 1], R[:, 1]), 0.06, 0.14)
    out["down"] = bent * low
    dist = np.linalg.norm(L - R, axis=-1)
    near = _ramp(-_window_min(dist, _frames(0.3, fps)), -0.28, -0.18)
    chest = np.minimum(
        _ramp(np.minimum(L[:, 1], R[:, 1]), -0.55, -0.45), _ramp(-np.maximum(L[:, 1], R[:, 1]), -0.25, -0.15)
    )
    front = _ramp(np.minimum(L[:, 2], R[:, 2]), 0.12, 0.20)
    crossed = _ramp(-L[:, 0], 0.0, 0.07) * _ramp(R[:, 0], 0.0, 0.07)
    out["clap"] = near * chest * front * (1.0 - crossed)
    hi_l = _ramp(L[:, 1] - head, 0.10, 0.20)
    hi_r = _ramp(R[:, 1] - head, 0.10, 0.20)
    low_l = _ramp(-L[:, 1], 0.10, 0.20)
    low_r = _ramp(-R[:, 1], 0.10, 0.20)
    out["wave"] = np.maximum(hi_l * low_r, hi_r * low_l)
    fwd_l = _ramp(L[:, 2], 0.34, 0.43) * _ramp(-np.abs(L[:, 1] - 0.05), -0.22, -0.15)
    fwd_r = _ramp(R[:, 2], 0.34, 0.43) * _ramp(-np.abs(R[:, 1] - 0.05), -0.22, -0.15)
    out["point"] = np.maximum(fwd_r * low_l, fwd_l * low_r)
    in_front = _ramp(np.minimum(L[:, 2], R[:, 2]), 0.05, 0.12)
    chest_h = _ramp(np.minimum(L[:, 1], R[:, 1]), -0.55, -0.40) * _ramp(
        -np.maximum(L[:, 1], R[:, 1]), -0.25, -0.10
    )
    out["no"] = crossed * in_front * chest_h
    out_l = _ramp(L[:, 0], 0.48, 0.58) * _ramp(-np.abs(L[:, 1]), -0.35, -0.25)
    out_r = _ramp(-R[:, 0], 0.48, 0.58) * _ramp(-np.abs(R[:, 1]), -0.35, -0.25)
    out["fly"] = out_l * out_r
    out["left"] = out_l * _ramp(R[:, 0], -0.50, -0.40)
    out["right"] = out_r * _ramp(-L[:, 0], -0.50, -0.40)
    # Whole-body gestures.
    lift_l, lift_r = f["lift_L"], f["lift_R"]
    out["jump"] = _ramp(_window_max(np.minimum(lift_l, lift_r), _frames(0.4, fps)), 0.06, 0.10)
    h = _frames(0.9, fps)
    out["step"] = _ramp(np.minimum(_window_max(lift_l, h), _window_max(lift_r, h)), 0.14, 0.19)
    hw = _frames(0.4, fps)
    yaw = f["yaw"]
    idx = np.arange(n)
    rate = np.abs(yaw[np.minimum(idx + hw, n - 1)] - yaw[np.maximum(idx - hw, 0)]) / (2.0 * hw / fps)
    out["turn"] = _ramp(np.degrees(rate), 55.0, 80.0)
    out["drop"] = _ramp(-f["hips"], -0.68, -0.60)
    twist = np.degrees(f["twist"])
    d2 = np.zeros(n)
    if n >= 3:
        d2[1:-1] = twist[2:] - 2.0 * twist[1:-1] + twist[:-2]
    out["shake"] = _ramp(_window_rms(d2, _frames(0.25, fps)), SHAKE_LO, SHAKE_HI)
    level = np.maximum(np.abs(L[:, 1]), np.abs(R[:, 1]))
    out["stop"] = (
        _ramp(np.minimum(L[:, 2], R[:, 2]), 0.30, 0.38)
        * _ramp(-level, -0.20, -0.12)
        * _ramp(dist, 0.24, 0.30)
    )
    d_heart = np.maximum(np.linalg.norm(L - HEART, axis=-1), np.linalg.norm(R - HEART, axis=-1))
    out["heart"] = _ramp(-d_heart, -0.16, -0.10)
    out["back"] = _ramp(-f["lean"], 0.075, 0.11)
    return {k: out[k] for k in KEYWORDS}


def gesture_presence(joints, start_frame: int, end_frame: int, fps: float = 30.0,
                     scores: dict[str, np.ndarray] | None = None) -> dict[str, float]:  # fmt: skip
    """Share of frames in ``[start_frame, end_frame)`` on which each gesture scores above 0.5."""
    s = gesture_scores(joints, fps) if scores is None else scores
    n = len(next(iter(s.values())))
    lo, hi = max(0, int(start_frame)), min(n, int(end_frame))
    if hi <= lo:
        return {k: 0.0 for k in KEYWORDS}
    return {k: float((v[lo:hi] > 0.5).mean()) for k, v in s.items()}


def detect_gesture(joints, start_frame: int, end_frame: int, fps: float = 30.0,
                   scores: dict[str, np.ndarray] | None = None) -> str | None:  # fmt: skip
    """The gesture dominant over frames ``[start_frame, end_frame)``, or None when no gesture is
    present (score > 0.5 on at least ``PRESENCE`` of the frames)."""
    pres = gesture_presence(joints, start_frame, end_frame, fps, scores)
    best = max(KEYWORDS, key=lambda k: pres[k])
    return best if pres[best] >= PRESENCE else None


def __getattr__(name: str):
    # 0.1 had the accuracy here (as ``synth.gestures``); say where it went.
    if name == "lyric_gesture_accuracy":
        raise AttributeError(
            "lyric_gesture_accuracy is a metric now: from justlmd.lmd_dataset.core.metrics import lyric_gesture_accuracy"
        )
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
