"""How human and how musical an LMD-Synth 3 folder's ground truth is, for its dataset card.

:func:`real_dance_report` reads every song of a generated folder (``smplfull.json`` + ``synth.json``)
and measures, beside the AIST++ dancers the dances were built from:

* ``fid_k`` / ``fid_g`` / ``div_k`` of 5 s segments (150 frames, corrected mode, 30 fps, both sets
  z-scored by the dancers' statistics; DESIGN §8) against the source dancers' segments;
* beat lock (PLV, DESIGN §6) of each dance to its own song's beat grid, beside the mean to the
  other songs' grids;
* foot sliding (cm per planted frame), beside the source dancers';
* the largest per-frame joint movement, the 99.9th percentile of the hands' and, within ±3 frames
  of a lyric line's start or end, their 99th percentile; the root's largest turn per frame.

:func:`card_section` formats it as Markdown; :func:`generate_dataset` appends it to the folder's
README when it builds with real dancers.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

HANDS = (20, 21, 22, 23)
LINE_CHANGE_FRAMES = 3  # "near a lyric line's start or end": within this many frames of it


def hand_steps(joints: np.ndarray) -> np.ndarray:
    """(T-1,) metres the faster hand joint (wrists and hands) moves from each frame to the next."""
    return np.linalg.norm(np.diff(joints[:, list(HANDS)], axis=0), axis=-1).max(axis=1)


def near_line_frames(spans, t0: float, num_steps: int, fps: float = 30.0) -> np.ndarray:
    """Sorted frame-step indices in ``[0, num_steps)`` within :data:`LINE_CHANGE_FRAMES` of any
    ``(start, end)`` second of ``spans`` (frame 0 at ``t0`` seconds)."""
    idx: set[int] = set()
    for start, end in spans:
        for t in (start, end):
            f = int(round((t - t0) * fps))
            idx.update(range(max(0, f - LINE_CHANGE_FRAMES), min(num_steps, f + LINE_CHANGE_FRAMES + 1)))
    return np.array(sorted(idx), dtype=np.int64)


def _songs(root: Path) -> list[tuple[Path, Path]]:
    out = []
    for sub in ("Songs_Synth", "Songs_Test"):
        for d in sorted((root / sub).glob("*")) if (root / sub).is_dir() else []:
            fit = d / "smplfull.json"
            if not fit.is_file():
                fit = d / "output-smpl-3d" / "smplfull.json"
            if fit.is_file() and (d / "synth.json").is_file():
                out.append((d, fit))
    return out


def real_dance_report(root: str | os.PathLike, library) -> dict:
    """Figures of the folder's ground truth beside ``library``'s dancers (a
    :class:`~justlmd.lmd_dataset.synth.real_dance.DanceLibrary`)."""
    from ..core.metrics import (
        beat_lock_or_nan,
        fid_and_diversity,
        foot_sliding,
        root_turn_per_frame,
        segments,
    )
    from ..core.motion import Motion

    songs = _songs(Path(root))
    if not songs:
        raise ValueError(f"{root}: no generated songs (Songs_Synth/*/smplfull.json + synth.json)")
    joints, poses, grids, spans, t0s = [], [], [], [], []
    for d, fit in songs:
        info = json.loads((d / "synth.json").read_text(encoding="utf-8"))
        m = Motion.load(fit)
        joints.append(m.joints().astype(np.float64))
        poses.append(m.poses.astype(np.float64))
        grids.append((np.asarray(info["beats"], np.float64) - info["t0"]) * 30.0)
        spans.append([(ln["start"], ln["end"]) for ln in info["lines"]])
        t0s.append(float(info["t0"]))
    gen = [s for j in joints for s in segments(j)]
    ref = [s for p in library.pieces for s in segments(p.joints)]
    out: dict = {"songs": len(songs), "segments": len(gen), "reference_segments": len(ref)}
    fd = fid_and_diversity(ref, gen)
    out.update({k: v for k, v in fd.items() if not k.endswith("_real")})
    out.update(div_k_dancers=fd["div_k_real"], div_g_dancers=fd["div_g_real"])
    own = [beat_lock_or_nan(j, g) for j, g in zip(joints, grids)]
    other = [beat_lock_or_nan(j, grids[(i + 1) % len(grids)]) for i, j in enumerate(joints)]
    out["beat_lock"] = float(np.nanmean(own))
    out["beat_lock_other"] = float(np.nanmean(other))
    out["foot_sliding_cm"] = float(np.mean([foot_sliding(j) for j in joints]))
    out["foot_sliding_cm_dancers"] = float(np.mean([foot_sliding(p.joints) for p in library.pieces]))
    hands = [hand_steps(j) for j in joints]
    out["max_joint_step_m"] = float(max(np.linalg.norm(np.diff(j, axis=0), axis=-1).max() for j in joints))
    out["hand_step_p999_m"] = float(np.percentile(np.concatenate(hands), 99.9))
    near = [h[near_line_frames(sp, t0, len(h))] for h, sp, t0 in zip(hands, spans, t0s)]
    out["near_line_hand_step_p99_m"] = float(np.percentile(np.concatenate(near), 99))
    turns = np.concatenate([root_turn_per_frame(p) for p in poses])
    out["max_root_turn_deg"] = float(turns.max())
    out["root_turn_p999_deg"] = float(np.percentile(turns, 99.9))
    d_hand = np.concatenate([hand_steps(p.joints) for p in library.pieces])
    out["hand_step_p999_m_dancers"] = float(np.percentile(d_hand, 99.9))
    out["hand_step_p99_m_dancers"] = float(np.percentile(d_hand, 99))
    return out


def card_section(r: dict) -> str:
    """The Markdown section of :func:`real_dance_report`'s figures."""
    return f"""## How human, how musical (measured on this folder's dances)

Against the AIST++ dancers the dances were built from ({r["reference_segments"]} segments of 5 s),
{r["segments"]} segments of 5 s from the {r["songs"]} songs (`justlmd.lmd_dataset.synth.quality`):

| figure | this folder | the source dancers |
|---|---:|---:|
| FID_k / FID_g (corrected, 30 fps, z-scored by the dancers) | {r["fid_k"]:.1f} / {r["fid_g"]:.1f} | 0 by definition |
| Div_k / Div_g | {r["div_k"]:.2f} / {r["div_g"]:.2f} | {r["div_k_dancers"]:.2f} / {r["div_g_dancers"]:.2f} |
| beat lock (PLV) to its own song's beats / other songs' beats | {r["beat_lock"]:.3f} / {r["beat_lock_other"]:.3f} | |
| foot sliding, cm per planted frame | {r["foot_sliding_cm"]:.3f} | {r["foot_sliding_cm_dancers"]:.3f} |
| hand movement per frame, 99.9th percentile | {r["hand_step_p999_m"]:.3f} m | {r["hand_step_p999_m_dancers"]:.3f} m |
| hand movement per frame within ±3 frames of a lyric line's start or end, 99th percentile | {r["near_line_hand_step_p99_m"]:.3f} m | {r["hand_step_p99_m_dancers"]:.3f} m (all frames) |
| largest movement of any joint in one frame | {r["max_joint_step_m"]:.3f} m | |
| root turn per frame, 99.9th percentile / largest | {r["root_turn_p999_deg"]:.1f}° / {r["max_root_turn_deg"]:.1f}° | |

Beat grids of the recordings are the tracker's estimates (`"estimated": true`), so beat lock there
is to the estimated grid.
"""


__all__ = [
    "HANDS",
    "LINE_CHANGE_FRAMES",
    "card_section",
    "hand_steps",
    "near_line_frames",
    "real_dance_report",
]
