"""``justlmd evaluate``: score a pipeline on a dataset split against its held-out ground truth.

For every song of the split the model dances to the song's music (and lyrics) over the span of
the ground-truth motion (capped by ``--max-seconds``); generated and real motion are cut into
the same 5 s segments (150 frames, 30 fps), on which the set metrics of
:mod:`justlmd.lmd_dataset.core.metrics` are computed:

* FID_k / FID_g against the real segments of the same split, Div_k / Div_g (z-scored by the real
  set's statistics; a zero-std dimension is only centred, where Bailando divides by std + 1e-10)
  — kinetic features use the corrected acceleration term unless ``--faithful``, and always the
  data's 30 fps frame time, not the reference's 1/60 s (FID_k / Div_k agree to ~6e-5 either
  way; the raw kinetic features do not);
* BAS, Bailando's direction (mean over **music** beats, sigma^2 = 9 frames^2 at 30 fps), music
  beats from the BEAT column of the 35-d music features (librosa);
* PFC (EDGE), mean over segments;
* foot sliding (cm per planted frame) over whole songs;
* beat lock (PLV of the motion beats to the song's beat grid, ``justlmd.lmd_dataset.core.metrics.beat_lock``)
  and, as its baseline, to the next song's grid over the same span (``beat_lock_other``);
  beats from ``synth.json`` when present (LMD-Synth), else librosa's;
* lyric-gesture accuracy over whole songs, on LMD-Synth only (``synth.json`` present).

Rows: the model; the model with the lyrics dropped at inference (music only); the ground truth;
"random" = the ground truth of another song of the split paired with this song's music/lyrics.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from justlmd.lmd_dataset.core.skeleton import WINDOW_FRAMES

SEGMENT_FRAMES = WINDOW_FRAMES
METRIC_KEYS = (
    "fid_k", "fid_g", "div_k", "div_g", "bas", "pfc", "foot_sliding_cm", "beat_lock", "beat_lock_other",
    "gesture_accuracy",
)  # fmt: skip


def song_beat_frames(song: dict[str, Any], y: np.ndarray, sr: int, n: int) -> np.ndarray:
    """The song's beats as (fractional) frames of its motion: ``synth.json``'s beats (exact for
    MIDI songs, estimated for recordings) when the song folder has one, else librosa's beats
    (the BEAT column of the music features)."""
    from justlmd.lmd_dataset.core.music import BEAT, music_features_at

    truth = Path(song["audio"]).parent / "synth.json"
    if truth.is_file():
        beats = np.asarray(json.loads(truth.read_text(encoding="utf-8"))["beats"], dtype=np.float64)
        return (beats - song["motion_offset"]) * 30.0
    col = music_features_at(y, sr, song["motion_offset"], n)[:, BEAT.start]
    return np.flatnonzero(col > 0.5).astype(np.float64)


def _segments(joints: np.ndarray, n: int = SEGMENT_FRAMES) -> list[tuple[int, np.ndarray]]:
    return [(s, joints[s : s + n]) for s in range(0, joints.shape[0] - n + 1, n)]


def load_songs(data_dir: str | Path, split: str, max_songs: int | None = None) -> list[dict[str, Any]]:
    """Rows of the builder's ``songs`` config for ``split`` (motion and lyrics, audio by path)."""
    from justlmd.lmd_dataset.hub.builder import build_dataset

    ds = build_dataset(data_dir, config_name="songs")
    if split not in ds:
        raise ValueError(f"{data_dir}: no {split!r} split (have: {', '.join(ds)})")
    d = ds[split].cast_column("audio", __import__("datasets").Audio(decode=False))
    if "has_audio" in d.features and not all(d["has_audio"]):
        mute = [i for i, a in zip(d["id"], d["has_audio"]) if not a]
        raise ValueError(
            f"{data_dir}: the {split!r} split has songs without audio.wav ({', '.join(mute)}); evaluation "
            "generates from the music, so every song needs its audio"
        )
    rows = []
    for i in range(len(d) if max_songs is None else min(max_songs, len(d))):
        r = d[i]
        rows.append(
            {
                "id": r["id"],
                "audio": r["audio"]["path"],
                "motion_offset": float(r["motion_offset"]),
                "poses": np.asarray(r["poses"], np.float32),
                "trans": np.asarray(r["trans"], np.float32),
                "lyrics": list(r["lyrics"]),
                "synthetic": bool(r["synthetic"]),
            }
        )
    return rows


def evaluate(
    pipe,
    data_dir: str | Path,
    split: str = "test",
    max_songs: int | None = None,
    max_seconds: float | None = 60.0,
    num_inference_steps: int | None = None,
    guidance_scale: float | None = None,
    lyrics_guidance_scale: float | None = None,
    seed: int = 0,
    faithful: bool = False,
    show_progress: bool = True,
    *,
    guidance_intervals: dict[str, float | None] | None = None,
) -> dict[str, Any]:
    """Generate for each song of ``split`` and score the rows described in the module docstring.

    Sampler settings left at None are the model's own (``LMDPipeline.sampler_settings``);
    ``guidance_intervals`` may name ``guidance_start`` / ``guidance_end`` /
    ``lyrics_guidance_start`` / ``lyrics_guidance_end``. The result's ``settings`` say what ran."""
    from tqdm.auto import tqdm

    from justlmd.lmd_dataset.core.lyrics import LyricLine
    from justlmd.lmd_dataset.core.metrics import foot_sliding
    from justlmd.lmd_dataset.core.motion import smpl_to_joints

    songs = load_songs(data_dir, split, max_songs)
    if not songs:
        raise ValueError(f"{data_dir}: the {split!r} split has no songs")
    synthetic = all(s["synthetic"] for s in songs)
    pipe.set_progress_bar_config(disable=True)

    systems = {"model": [], "model (music only)": [], "ground truth": [], "random": []}
    per_song: dict[str, dict[str, list]] = {k: {"foot_sliding_cm": [], "_joints": []} for k in systems}
    song_beats: list[np.ndarray | None] = [None] * len(songs)
    beats_per_seg: list[np.ndarray] = []
    gesture: dict[str, list[float]] = {k: [] for k in systems}
    t_start = time.time()
    gen_seconds = 0.0
    gt_joints = [smpl_to_joints(s["poses"].astype(np.float64), s["trans"].astype(np.float64)) for s in songs]
    # What the model samples with (its own defaults; a student's folded guidance), resolved once.
    run = pipe.sampler_settings(
        num_inference_steps, guidance_scale, lyrics_guidance_scale, **(guidance_intervals or {})
    )
    for i, song in enumerate(tqdm(songs, desc=f"evaluate {split}", disable=not show_progress)):
        lines = [LyricLine(d["text"], d["start"], d["end"]) for d in song["lyrics"]]
        per, beat_col, song_beats[i], seconds = _song_dances(
            pipe, song, lines, gt_joints, i, run, max_seconds, seed
        )
        gen_seconds += seconds
        for name, j in per.items():
            per_song[name]["foot_sliding_cm"].append(foot_sliding(j))
            per_song[name]["_joints"].append(j)
        for s, _ in _segments(per["model"]):
            beats_per_seg.append(np.flatnonzero(beat_col[s : s + SEGMENT_FRAMES] > 0.5))
        for name, j in per.items():
            systems[name].extend(seg for _, seg in _segments(j))
            if synthetic:
                from justlmd.lmd_dataset.core.metrics import lyric_gesture_accuracy

                acc = lyric_gesture_accuracy(j, lines, fps=30.0, t0=song["motion_offset"])
                if acc is not None:
                    gesture[name].append(acc)
    real = systems["ground truth"]
    rows = {
        name: _system_row(segs, real, beats_per_seg, faithful, gesture[name], per_song[name], song_beats)
        for name, segs in systems.items()
    }
    return {
        "split": split,
        "data_dir": str(data_dir),
        "songs": len(songs),
        "segments": len(real),
        "synthetic": synthetic,
        "settings": {
            **run,
            "distillation": pipe.distillation,
            "seed": seed,
            "max_seconds": max_seconds,
            "faithful": faithful,
            "bas": "music beats (Bailando), sigma^2=9, 30 fps",
        },
        "generation_seconds": gen_seconds,
        "wall_seconds": time.time() - t_start,
        "rows": rows,
        **rows["model"],
    }


def _song_dances(pipe, song: dict, lines: list, gt_joints: list, i: int, run: dict, max_seconds, seed: int):
    """The four dances of song ``i`` as joints (the model with its lyrics, music only, the
    ground truth, another song's ground truth), its BEAT column and beat grid, and the seconds
    the model's lyric run took."""
    import torch

    from justlmd.lmd_dataset.core.music import BEAT, load_audio, music_features_at

    fps = 30.0
    n = gt_joints[i].shape[0]
    if max_seconds is not None:
        n = min(n, int(max_seconds * fps))
    n = (n // SEGMENT_FRAMES) * SEGMENT_FRAMES or n
    y, sr = load_audio(song["audio"])
    kw = dict(sampling_rate=sr, start=song["motion_offset"], duration=n / fps, **run, output_type="joints")
    t0 = time.time()
    full = pipe(y, lines, generator=torch.Generator().manual_seed(seed + i), **kw).joints[0]
    seconds = time.time() - t0
    # No lyrics: the full and music-only guidance rows coincide, so g_l has no effect here.
    music_only = pipe(y, None, generator=torch.Generator().manual_seed(seed + i), **kw).joints[0]
    other = gt_joints[(i + 1) % len(gt_joints)]
    if other.shape[0] < n:  # tile the other song's motion to this length
        other = np.concatenate([other] * (n // other.shape[0] + 1))[:n]
    per = {
        "model": full[:n],
        "model (music only)": music_only[:n],
        "ground truth": gt_joints[i][:n],
        "random": other[:n],
    }
    beat_col = music_features_at(y, sr, song["motion_offset"], n)[:, BEAT.start]
    return per, beat_col, song_beat_frames(song, y, sr, n), seconds


def _system_row(
    segs, real, beats_per_seg, faithful: bool, gesture: list[float], per_song: dict, song_beats
) -> dict:
    """One system's row: the motion-set metrics, gesture accuracy, foot sliding and beat lock
    on each song's own grid beside the next song's."""
    from justlmd.lmd_dataset.core.metrics import beat_lock, evaluate_motion_set

    m = evaluate_motion_set(segs, real, beats_per_seg, faithful=faithful)
    m["gesture_accuracy"] = float(np.mean(gesture)) if gesture else None
    m["foot_sliding_cm"] = float(np.mean(per_song["foot_sliding_cm"]))
    own, other = [], []
    n_songs = len(song_beats)
    for i, j in enumerate(per_song["_joints"]):
        b = song_beats[i]
        b = b[(b >= -30) & (b < j.shape[0] + 30)]
        if b.size >= 2:
            own.append(beat_lock(j, b))
        if n_songs > 1:
            # The next song's grid on its own clock (frames of its motion), unshifted.
            ob = song_beats[(i + 1) % n_songs]
            ob = ob[(ob >= -30) & (ob < j.shape[0] + 30)]
            if ob.size >= 2:
                other.append(beat_lock(j, ob))
    m["beat_lock"] = float(np.nanmean(own)) if own and not np.all(np.isnan(own)) else None
    m["beat_lock_other"] = float(np.nanmean(other)) if other and not np.all(np.isnan(other)) else None
    return {k: m.get(k) for k in METRIC_KEYS}


def add_arguments(p: argparse.ArgumentParser) -> None:
    from .sampler_flags import add_sampler_arguments

    p.add_argument("--model", required=True, help="pipeline folder (LMDPipeline.save_pretrained)")
    p.add_argument("--data", required=True, help="raw JustLMD / LMD-Synth folder (Songs_*/<song>/)")
    p.add_argument("--split", default="test", help="split to score (default: %(default)s)")
    p.add_argument("--json", dest="json_out", help="write the figures to this JSON file")
    p.add_argument("--max-songs", type=int, default=None, help="only the first N songs")
    p.add_argument("--max-seconds", type=float, default=60.0, help="seconds per song (default: %(default)s)")
    add_sampler_arguments(p)
    p.add_argument(
        "--scheduler", default=None, help="ddim|ddpm|dpmsolver|unipc|euler (default: the pipeline's)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--faithful",
        action="store_true",
        help="AIST++'s buggy kinetic acceleration term and 1/120 s geometric velocities, for "
        "comparability (kinetic features stay at the data's fps, not the reference's 1/60 s)",
    )


def run(args: argparse.Namespace) -> int:
    from justlmd.lmd_dataset.core.io_utils import atomic_path
    from justlmd.lmd_dataset.core.metrics import format_table

    from .pipeline_lmd import load_pipeline
    from .sampler_flags import check_interval_flags, resolve_sampler_flags

    intervals = check_interval_flags(args)  # before the model loads
    pipe = load_pipeline(args.model)
    # With the model's own defaults too, before any dance is made.
    resolve_sampler_flags(pipe, args.model, args.steps, args.guidance, args.lyrics_guidance, intervals)
    if args.scheduler:
        from justlmd.models.diffusion import swap_sampler

        # Only the sampler changes: a model trained with other betas keeps its noise schedule.
        pipe.scheduler = swap_sampler(pipe.scheduler, args.scheduler)
    result = evaluate(
        pipe,
        args.data,
        args.split,
        args.max_songs,
        args.max_seconds,
        args.steps,
        args.guidance,
        args.lyrics_guidance,
        args.seed,
        args.faithful,
        guidance_intervals=intervals,
    )
    print(
        f"{result['songs']} songs, {result['segments']} segments of 5 s ({args.split} split of {args.data})"
    )
    print(format_table(result["rows"]))
    if args.json_out:
        with atomic_path(args.json_out) as tmp:
            tmp.write_text(json.dumps(result, indent=2))
        print(f"wrote {args.json_out}")
    return 0
