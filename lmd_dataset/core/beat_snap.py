"""Beat snapping: a gentle time warp that lands a dance's kinematic beats on the music's beats.

A dancer's *kinematic beats* are the moments the body comes to rest between two movements
(:func:`justlmd.lmd_dataset.core.metrics.motion_beat_frames`: minima of the smoothed mean joint
speed). A dance that is on the music has them on the music's beats (or half / double time). This
module moves each of them to the nearest music beat by re-timing the motion: the output frame
``t`` shows the input at source frame ``s(t)``, a monotone, C1 curve (PCHIP) through the anchors
``(music beat, kinematic beat)``. The anchors are chosen so that the dance nowhere plays more than
``max_rate`` times faster or slower than it was generated (dynamic programming: the most anchors
whose consecutive slopes all stay within ``[1 / max_rate, max_rate]``; the smooth curve between two
anchors may overshoot that by up to about 10 %), and the first and last frames stay where they
are, so the dance keeps its length and every frame stays within about half a beat of where it was.

It is what LMD-Synth 3 does to real dancers (their beats warped onto the song's grid), applied to
a generated dance; the pipeline's ``beat_snap`` option runs it on the beats it tracked in the song.
Rotations are re-sampled in 6-D (linear between neighbouring frames, re-orthonormalised on
decoding), the root position linearly (so its speed scales with the local rate), the contact
channels linearly (the foot lock thresholds them afterwards).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from .metrics import motion_beat_frames
from .motion import MOTION_DIM, features_to_joints

__all__ = ["MAX_RATE", "SnapResult", "beat_snap_curve", "resample_frames", "snap_features_to_beats"]

#: The warped dance plays at most this much faster (or 1/this slower) than it was generated.
MAX_RATE = 1.4


class SnapResult(NamedTuple):
    """A beat-snapping warp: the output frame ``t`` shows the input at ``source_frames[t]``."""

    source_frames: np.ndarray  #: (T,) float64, increasing, first 0 and last T - 1
    anchors: np.ndarray  #: (K, 2) ``(output frame, source frame)``: (music beat, kinematic beat)


def _check_rate(max_rate: float) -> float:
    if not (isinstance(max_rate, (int, float)) and np.isfinite(max_rate) and max_rate > 1.0):
        raise ValueError(f"max_rate must be a number > 1 (how much faster or slower), got {max_rate!r}")
    return float(max_rate)


def _candidates(motion_beats: np.ndarray, grid: np.ndarray, last: float) -> np.ndarray:
    """(M, 2) ``(music beat, kinematic beat)`` pairs: each kinematic beat with its nearest music
    beat inside the clip; a music beat claimed twice keeps the closer kinematic beat."""
    grid = grid[(grid > 0.0) & (grid < last)]
    if grid.size == 0 or motion_beats.size == 0:
        return np.zeros((0, 2))
    k = np.abs(motion_beats[:, None] - grid[None, :]).argmin(1)
    best: dict[int, float] = {}
    for m, j in zip(motion_beats, k):
        if j not in best or abs(m - grid[j]) < abs(best[j] - grid[j]):
            best[int(j)] = float(m)
    return np.array([(grid[j], m) for j, m in sorted(best.items())], dtype=np.float64).reshape(-1, 2)


def _chain(points: np.ndarray, max_rate: float) -> np.ndarray:
    """The longest chain from ``points[0]`` to ``points[-1]`` (both kept) whose every step
    increases both coordinates with a slope within ``[1 / max_rate, max_rate]``."""
    n = len(points)
    score = np.full(n, -1, dtype=np.int64)
    prev = np.full(n, -1, dtype=np.int64)
    score[0] = 0
    for k in range(1, n):
        d = points[k] - points[:k]
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = d[:, 1] / d[:, 0]
        ok = (
            (d[:, 0] > 0) & (d[:, 1] > 0) & (slope >= 1.0 / max_rate) & (slope <= max_rate) & (score[:k] >= 0)
        )
        if ok.any():
            p = int(np.flatnonzero(ok)[np.argmax(score[:k][ok])])
            score[k], prev[k] = score[p] + 1, p
    # points[-1] is always reached: the two ends alone are a valid chain (slope 1)
    keep, k = [], n - 1
    while k >= 0:
        keep.append(k)
        k = int(prev[k])
    return points[keep[::-1]]


def beat_snap_curve(motion_beats, music_beats, num_frames: int, max_rate: float = MAX_RATE) -> SnapResult:
    """The warp that lands ``motion_beats`` on ``music_beats``.

    Args:
        motion_beats: kinematic beats of the dance, frames (30 fps), increasing.
        music_beats: the music's beats in the same frames (fractional allowed); beats outside
            ``(0, num_frames - 1)`` are ignored.
        num_frames: T, the dance's length in frames (>= 2).
        max_rate: the largest local speed-up or slow-down (> 1).
    Returns:
        :class:`SnapResult`: ``source_frames (T,)`` float64, increasing, ``[0] = 0`` and
        ``[-1] = T - 1``; the anchors ``(K, 2)``.
    """
    max_rate = _check_rate(max_rate)
    if int(num_frames) < 2:
        raise ValueError(f"num_frames must be at least 2, got {num_frames!r}")
    last = float(num_frames - 1)
    m = np.asarray(motion_beats, dtype=np.float64).reshape(-1)
    g = np.asarray(music_beats, dtype=np.float64).reshape(-1)
    if not (np.isfinite(m).all() and np.isfinite(g).all()):
        raise ValueError("motion and music beats must be finite frame positions")
    cand = _candidates(np.sort(m), np.sort(g), last)
    ends = np.array([[0.0, 0.0], [last, last]])
    chain = _chain(np.concatenate([ends[:1], cand, ends[1:]]), max_rate)
    t = np.arange(num_frames, dtype=np.float64)
    if len(chain) <= 2:
        return SnapResult(t, np.zeros((0, 2)))
    from scipy.interpolate import PchipInterpolator

    src = PchipInterpolator(chain[:, 0], chain[:, 1])(t)
    src = np.clip(np.maximum.accumulate(src), 0.0, last)
    src[0], src[-1] = 0.0, last  # exactly: round-off must not move the ends
    return SnapResult(src, chain[1:-1])


def resample_frames(features: torch.Tensor, source_frames: np.ndarray) -> torch.Tensor:
    """``features (T, C)`` read at fractional ``source_frames (T',)`` by linear interpolation
    between the neighbouring frames (6-D rotations stay valid after Gram-Schmidt on decoding)."""
    s = torch.as_tensor(source_frames, dtype=torch.float64, device=features.device)
    lo = s.floor().long().clamp(0, features.shape[0] - 1)
    hi = (lo + 1).clamp(max=features.shape[0] - 1)
    w = (s - lo.to(s.dtype)).to(features.dtype)[:, None]
    return features[lo] + w * (features[hi] - features[lo])


def snap_features_to_beats(
    features: torch.Tensor, music_beats, max_rate: float = MAX_RATE
) -> tuple[torch.Tensor, list[np.ndarray]]:
    """Beat-snap each dance of ``features (B, T, 151)`` (raw, not normalised; 30 fps) onto
    ``music_beats`` (frames of the same clip, e.g. ``(beat_seconds - start) * 30``).

    Returns the re-timed features (same shape, dtype and device) and, per dance, its anchors
    ``(K, 2)`` (output frame, source frame); a dance with no anchor is returned unchanged.
    """
    if features.ndim != 3 or features.shape[-1] != MOTION_DIM:
        raise ValueError(f"features must be (B, T, {MOTION_DIM}), got {tuple(features.shape)}")
    out, anchors = features.clone(), []
    if features.shape[1] < 2:
        return out, [np.zeros((0, 2)) for _ in range(features.shape[0])]
    joints = features_to_joints(features.detach().double().cpu()).numpy()
    for b in range(features.shape[0]):
        curve = beat_snap_curve(motion_beat_frames(joints[b]), music_beats, features.shape[1], max_rate)
        anchors.append(curve.anchors)
        if len(curve.anchors):
            out[b] = resample_frames(features[b], curve.source_frames)
    return out, anchors
