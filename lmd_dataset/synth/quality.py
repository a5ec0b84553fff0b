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

from ..skeleton import WINDOW_FRAMES

SEG = WINDOW_FRAMES
HANDS = (20, 21, 22, 23)


def _segments(j: np.ndarray) -> list[np.ndarray]:
    return [j[s : s + SEG] for s in range(0, j.shape[0] - SEG + 1, SEG)]


def _root_turn(poses: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    q = Rotation.from_rotvec(np.asarray(poses, np.float64)[:, :3]).as_quat()
    return np.degrees(2.0 * np.arccos(np.abs((q[1:] * q[:-1]).sum(-1)).clip(max=1.0)))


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
    from ..metrics import (
        beat_lock,
        diversity,
        foot_sliding,
        frechet_distance,
        geometric_features,
        kinetic_features,
        normalize_features,
    )
    from ..motion import Motion

    songs = _songs(Path(root))
    if not songs:
        raise ValueError(f"{root}: no generated songs (Songs_Synth/*/smplfull.json + synth.json)")
    joints, poses, grids, lines, t0s = [], [], [], [], []
    for d, fit in songs:
        info = json.loads((d / "synth.json").read_text(encoding="utf-8"))
        m = Motion.load(fit)
        joints.append(m.joints().astype(np.float64))
        poses.append(m.poses.astype(np.float64))
        grids.append((np.asarray(info["beats"], np.float64) - info["t0"]) * 30.0)
        lines.append(info["lines"])
        t0s.append(float(info["t0"]))
    gen = [s for j in joints for s in _segments(j)]
    ref = [s for p in library.pieces for s in _segments(p.joints)]
    out: dict = {"songs": len(songs), "segments": len(gen), "reference_segments": len(ref)}
    for key, fn in (("k", kinetic_features), ("g", geometric_features)):
        r = np.stack([fn(s) for s in ref])
        g = np.stack([fn(s) for s in gen])
        rz, gz, mean, std = normalize_features(r, g)
        out[f"fid_{key}"] = frechet_distance(rz, gz)
        out[f"div_{key}"] = diversity(g, mean, std)
        out[f"div_{key}_dancers"] = diversity(r, mean, std)

    def lock(j, g):
        g = g[(g >= -30) & (g < j.shape[0] + 30)]
        return beat_lock(j, g) if g.size >= 2 else float("nan")

    own = [lock(j, g) for j, g in zip(joints, grids)]
    other = [lock(j, grids[(i + 1) % len(grids)]) for i, j in enumerate(joints)]
    out["beat_lock"] = float(np.nanmean(own))
    out["beat_lock_other"] = float(np.nanmean(other))
    out["foot_sliding_cm"] = float(np.mean([foot_sliding(j) for j in joints]))
    out["foot_sliding_cm_dancers"] = float(np.mean([foot_sliding(p.joints) for p in library.pieces]))
    steps = [np.linalg.norm(np.diff(j, axis=0), axis=-1) for j in joints]
    hand = np.concatenate([s[:, list(HANDS)].max(axis=1) for s in steps])
    out["max_joint_step_m"] = float(max(s.max() for s in steps))
    out["hand_step_p999_m"] = float(np.percentile(hand, 99.9))
    near = []
    for s, ls, t0 in zip(steps, lines, t0s):
        idx = set()
        for ln in ls:
            for t in (ln["start"], ln["end"]):
                f = int(round((t - t0) * 30))
                idx.update(range(max(0, f - 3), min(len(s), f + 4)))
        if idx:
            near.append(s[sorted(idx)][:, list(HANDS)].max(axis=1))
    out["near_line_hand_step_p99_m"] = float(np.percentile(np.concatenate(near), 99))
    turns = np.concatenate([_root_turn(p) for p in poses])
    out["max_root_turn_deg"] = float(turns.max())
    out["root_turn_p999_deg"] = float(np.percentile(turns, 99.9))
    d_hand = np.concatenate(
        [
            np.linalg.norm(np.diff(p.joints, axis=0), axis=-1)[:, list(HANDS)].max(axis=1)
            for p in library.pieces
        ]
    )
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


__all__ = ["card_section", "real_dance_report"]
