"""Gesture detectors on joint positions, and the lyric-gesture accuracy of a dance.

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
body-frame coordinates, ``head`` the head joint's height over the shoulders, about 0.14 m):

=====  ==========================================================================================
up     both wrists above the head: ``min(L.y, R.y) - head`` from 0.04 to 0.16 m (the gesture
       gives about 0.3 m; the base dance's arms stay below -0.05 m)
down   bent forward and reaching low: the shoulders less than 0.44 .. 0.37 m above the pelvis
       (0.48 m upright, about 0.3 m in the gesture) and both wrists 0.06 .. 0.14 m below it
clap   the wrists meet in front of the chest: the smallest wrist distance within +-0.3 s below
       0.28 .. 0.18 m (about 0.05 m in the gesture), both wrists between 0.45 m below and 0.15 m above the shoulders, at least
       0.12 .. 0.20 m in front, and not crossed (see no)
wave   one wrist well above the head (``y - head`` 0.10 .. 0.20 m), the other below the
       shoulders (``y`` -0.10 .. -0.20 m)
point  one wrist far forward (``z`` 0.34 .. 0.43 m) at shoulder height (``|y - 0.05|`` below
       0.22 .. 0.15 m), the other wrist low (``y`` -0.10 .. -0.20 m)
no     forearms crossed: each wrist past the midline on the other side (``L.x`` and ``-R.x``
       below 0 .. -0.07 m), in front (``z`` 0.05 .. 0.12 m), near chest height
fly    both wrists far out to their own side: ``L.x``, ``-R.x`` above 0.48 .. 0.58 m, at
       shoulder height +- 0.25 .. 0.35 m
left   the left wrist far out (as for fly) and the right one not (``-R.x`` below 0.50 .. 0.40 m)
=====  ==========================================================================================

A gesture is **present** on a segment of frames when its score is above 0.5 on at least
``PRESENCE`` (60 %) of them. :func:`detect_gesture` returns the present gesture with the most
such frames (or None); :func:`lyric_gesture_accuracy` counts a keyword line as correct when the
called-for gesture is present and no other gesture is.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .lyrics import KEYWORDS, keyword_of

__all__ = [
    "KEYWORDS",
    "PRESENCE",
    "body_frame_features",
    "gesture_scores",
    "detect_gesture",
    "gesture_presence",
    "lyric_gesture_accuracy",
    "keyword_of",
]

PRESENCE = 0.6  # share of a segment's frames on which a gesture must score > 0.5

_L_HIP, _R_HIP, _HEAD, _L_SH, _R_SH, _L_WR, _R_WR = 1, 2, 15, 16, 17, 20, 21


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


def body_frame_features(joints) -> dict[str, np.ndarray]:
    """Wrists and head in the body frame.

    Returns ``{"L": (T, 3), "R": (T, 3), "head": (T,), "pelvis": (T,)}``: wrist coordinates
    (x left, y up, z forward, metres from the shoulder midpoint), the head joint's height over
    the shoulders and the pelvis's height relative to the shoulders (about -0.48 m upright).
    """
    j = _check_joints(joints)
    lat = (j[:, _L_HIP] - j[:, _R_HIP]) + (j[:, _L_SH] - j[:, _R_SH])
    lat[:, 1] = 0.0
    norm = np.linalg.norm(lat, axis=-1, keepdims=True)
    lat = np.where(norm > 1e-6, lat / np.maximum(norm, 1e-9), np.array([1.0, 0.0, 0.0]))
    up = np.array([0.0, 1.0, 0.0])
    fwd = np.cross(lat, up)
    origin = 0.5 * (j[:, _L_SH] + j[:, _R_SH])

    def local(p: np.ndarray) -> np.ndarray:
        d = p - origin
        return np.stack([(d * lat).sum(-1), d[:, 1], (d * fwd).sum(-1)], -1)

    return {
        "L": local(j[:, _L_WR]),
        "R": local(j[:, _R_WR]),
        "head": j[:, _HEAD, 1] - origin[:, 1],
        "pelvis": j[:, 0, 1] - origin[:, 1],
    }


def _window_min(x: np.ndarray, half: int) -> np.ndarray:
    from scipy.ndimage import minimum_filter1d

    return minimum_filter1d(x, size=2 * half + 1, mode="nearest")


def gesture_scores(joints, fps: float = 30.0) -> dict[str, np.ndarray]:
    """Per-frame score in [0, 1] of every gesture: ``{keyword: (T,)}`` (see the module table)."""
    f = body_frame_features(joints)
    L, R, head, pelvis = f["L"], f["R"], f["head"], f["pelvis"]
    out: dict[str, np.ndarray] = {}
    out["up"] = _ramp(np.minimum(L[:, 1], R[:, 1]) - head, 0.04, 0.16)
    # Bent forward: the shoulders sink toward the pelvis (0.48 m above it upright) and both
    # wrists hang well below the pelvis (hanging arms of an upright dancer end near its height).
    bent = _ramp(pelvis, -0.44, -0.37)
    low = _ramp(pelvis - np.maximum(L[:, 1], R[:, 1]), 0.06, 0.14)
    out["down"] = bent * low
    dist = np.linalg.norm(L - R, axis=-1)
    near = _ramp(-_window_min(dist, max(1, int(round(0.3 * fps)))), -0.28, -0.18)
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


def _line_fields(line) -> tuple[str, float, float, str | None]:
    if isinstance(line, dict):
        text = str(line.get("text", ""))
        start, end = float(line["start"]), float(line["end"])
        g = line.get("gesture", keyword_of(text))
    else:
        text = str(getattr(line, "text", ""))
        start, end = float(line.start), float(line.end)
        g = getattr(line, "gesture", None) or keyword_of(text)
    return text, start, end, g


def lyric_gesture_accuracy(
    joints, lines: Sequence, fps: float = 30.0, t0: float = 0.0, keywords: Sequence[str] | None = None
) -> float | None:
    """Fraction of keyword lines during which the called-for gesture, and no other, is present.

    Args:
        joints: (T, 24, 3) joint positions, metres, y-up; frame ``f`` is at time ``t0 + f / fps``.
        lines: lyric lines (``LyricLine``/``SynthLine`` objects or dicts with ``text``, ``start``,
            ``end`` in seconds and optionally ``gesture``); a line's keyword is its ``gesture``
            field when given, else ``keyword_of(text)``.
        keywords: restrict to these keywords (default: all of :data:`KEYWORDS`).

    Returns the accuracy in [0, 1], or None when no line calls for a gesture within the motion.
    """
    allowed = set(KEYWORDS if keywords is None else keywords)
    unknown = allowed - set(KEYWORDS)
    if unknown:
        raise ValueError(f"unknown gesture keywords {sorted(unknown)}; expected some of {list(KEYWORDS)}")
    j = _check_joints(joints)
    scores = gesture_scores(j, fps)
    n = j.shape[0]
    hits, total = 0, 0
    for line in lines:
        _, start, end, g = _line_fields(line)
        if g is None or g not in allowed:
            continue
        lo = int(np.ceil((start - t0) * fps - 1e-6))
        hi = int(np.ceil((end - t0) * fps - 1e-6))
        lo, hi = max(lo, 0), min(hi, n)
        if hi - lo < max(3, int(0.25 * fps)):
            continue  # (almost) outside the motion
        pres = gesture_presence(j, lo, hi, fps, scores)
        present = {k for k, v in pres.items() if v >= PRESENCE}
        total += 1
        hits += int(present == {g})
    return None if total == 0 else hits / total
