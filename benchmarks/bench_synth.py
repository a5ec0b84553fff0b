"""LMD-Synth benchmark: generate a small set and measure what it claims.

    OMP_NUM_THREADS=1 python benchmarks/bench_synth.py [--hours 0.25] [--seed 123] [--workers 2]

Reports, over the generated songs (read back from ``smplfull.json`` exactly as the builder does):

* BAS against the known beats (``synth.json``), Bailando's direction (mean over music beats) and
  FACT/EDGE's (mean over motion beats), and Bailando's against librosa's beats of the audio
  (``lmd_dataset.music.beat_frames``, what an evaluation on real songs would use);
* PFC (EDGE's physical foot contact, ``lmd_dataset.metrics``) per song and averaged over 5 s
  clips as EDGE reports it (AIST++ ground truth: 1.332);
* foot sliding: ``lmd_dataset.metrics.foot_sliding`` (cm per planted frame, contacts by the 1 cm
  per frame speed rule) and the horizontal drift of the feet on the frames the generator planted;
* lyric-gesture accuracy on the generator's own output, with the keyword lines' gestures
  shuffled (20 permutations per song), with the lyrics of the next song, and on the motion with
  noise added (smooth 5 deg rotation noise on every joint, like a model's imprecision);
* librosa's beats vs the known ones (median lag, share within 2 frames after removing it);
* generation speed in minutes of wall time per hour of audio, with the workers used.

Writes ``benchmarks/results/synth.json`` and prints a table. Every figure is measured here.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _noisy_joints(motion, rng: np.random.Generator, deg: float = 5.0) -> np.ndarray:
    """Joints of ``motion`` with smooth random rotation noise (~``deg`` deg, 0.3 s correlation)."""
    from scipy.ndimage import gaussian_filter1d

    from lmd_dataset.motion import smpl_to_joints

    poses = motion.poses.astype(np.float64).reshape(-1, 24, 3)
    noise = gaussian_filter1d(rng.standard_normal(poses.shape), sigma=9.0, axis=0)
    noise *= np.radians(deg) / max(float(noise.std()), 1e-9)
    noise[:, 0] = 0.0  # keep the global orientation
    return smpl_to_joints((poses + noise).reshape(-1, 72), motion.trans.astype(np.float64))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=0.25)
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None, help="keep the generated set here (default: a temp folder)")
    ap.add_argument("--json", default=str(REPO / "benchmarks" / "results" / "synth.json"))
    args = ap.parse_args(argv)

    import soundfile as sf

    from lmd_dataset import metrics
    from lmd_dataset.easymocap import load_smplfull, smplfit_to_motion
    from lmd_dataset.io_utils import atomic_path
    from lmd_dataset.music import beat_frames
    from lmd_dataset.synth import gestures
    from lmd_dataset.synth.generate import generate_dataset, synthesize

    tmp = None
    if args.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench-synth-")
        out = Path(tmp.name) / "set"
    else:
        out = Path(args.out)
    t_start = time.perf_counter()
    summary = generate_dataset(out, hours=args.hours, seed=args.seed, workers=args.workers, overwrite=True)
    gen_wall = time.perf_counter() - t_start
    audio_h = summary["seconds"] / 3600.0

    rng = np.random.default_rng(0)
    rows = []
    joints_all, truths = [], []
    for sj in sorted(out.glob("Songs_*/*/synth.json")):
        song = sj.parent
        t = json.loads(sj.read_text())
        smpl = song / "smplfull.json"
        if not smpl.is_file():
            smpl = song / "output-smpl-3d" / "smplfull.json"
        motion = smplfit_to_motion(load_smplfull(smpl))
        j = motion.joints().astype(np.float64)
        n = len(j)
        known = (np.asarray(t["beats"]) - t["t0"]) * 30.0
        known = known[(known >= 0) & (known < n)]
        audio, sr = sf.read(str(song / "audio.wav"), dtype="float32")
        lib_all = beat_frames(audio, sr).astype(np.float64)
        lib = lib_all - t["t0"] * 30.0
        lib = lib[(lib >= 0) & (lib < n)]
        # librosa vs known beats (audio clock, 30 fps frames), after its start-up
        det = lib_all[lib_all > 60]
        grid = np.asarray(t["beats"]) * 30.0
        d = det[:, None] - grid[None, :]
        nearest = d[np.arange(len(det)), np.abs(d).argmin(axis=1)]
        lag = float(np.median(nearest))
        clip_pfc = [metrics.physical_foot_contact(j[s : s + 150]) for s in range(0, n - 149, 150)]
        dance = synthesize(t["seed"], t["requested_seconds"]).dance
        planted = dance.planted
        drift = []
        for side, (ankle, toe) in enumerate(((7, 10), (8, 11))):
            both = planted[1:, side] & planted[:-1, side]
            for joint in (ankle, toe):
                drift.append(np.linalg.norm(np.diff(j[:, joint][:, [0, 2]], axis=0), axis=-1)[both])
        drift = np.concatenate(drift)
        kw = [i for i, ln in enumerate(t["lines"]) if ln["gesture"]]
        shuffled = []
        for _ in range(20):
            perm = rng.permutation(len(kw))
            lines = [dict(ln) for ln in t["lines"]]
            for i, k in zip(kw, perm):
                lines[i]["gesture"] = t["lines"][kw[k]]["gesture"]
            shuffled.append(gestures.lyric_gesture_accuracy(j, lines, t0=t["t0"]))
        rows.append(
            {
                "song": song.name,
                "split": song.parent.name,
                "tempo": t["tempo"],
                "seconds": n / 30.0,
                "bas_music_known": metrics.beat_align_score(j, known),
                "bas_motion_known": metrics.beat_align_score(j, known, direction="motion"),
                "bas_music_librosa": metrics.beat_align_score(j, lib) if len(lib) else None,
                "pfc_song": metrics.physical_foot_contact(j),
                "pfc_clips": float(np.mean(clip_pfc)) if clip_pfc else None,
                "foot_sliding_cm": metrics.foot_sliding(j),
                "planted_drift_mm": float(drift.mean() * 1000.0) if len(drift) else 0.0,
                "planted_drift_max_mm": float(drift.max() * 1000.0) if len(drift) else 0.0,
                "keyword_lines": len(kw),
                "gesture_acc": gestures.lyric_gesture_accuracy(j, t["lines"], t0=t["t0"]),
                "gesture_acc_shuffled": float(np.mean([a for a in shuffled if a is not None]))
                if kw
                else None,
                "gesture_acc_noisy": gestures.lyric_gesture_accuracy(
                    _noisy_joints(motion, rng), t["lines"], t0=t["t0"]
                ),
                "librosa_lag_frames": lag,
                "librosa_within2": float(np.mean(np.abs(nearest - lag) <= 2.0)),
                "librosa_tempo_ratio": float(np.median(np.diff(det)) / (1800.0 / t["tempo"])),
            }
        )
        joints_all.append(j)
        truths.append(t)
    # Lyrics of the next song laid over each motion (lines permuted between songs).
    cross = []
    for i, j in enumerate(joints_all):
        other = truths[(i + 1) % len(truths)]
        a = gestures.lyric_gesture_accuracy(j, other["lines"], t0=other["t0"])
        if a is not None and len(truths) > 1:
            cross.append(a)

    def wmean(key: str, weight: str = "seconds") -> float | None:
        vals = [(r[key], r[weight]) for r in rows if r[key] is not None and r[weight]]
        if not vals:
            return None
        v, w = np.array(vals, dtype=np.float64).T
        return float((v * w).sum() / w.sum())

    agg = {
        "songs": len(rows),
        "audio_hours": audio_h,
        "motion_hours": sum(r["seconds"] for r in rows) / 3600.0,
        "bas_music_known": wmean("bas_music_known"),
        "bas_motion_known": wmean("bas_motion_known"),
        "bas_music_librosa": wmean("bas_music_librosa"),
        "pfc_song": wmean("pfc_song"),
        "pfc_clips": wmean("pfc_clips"),
        "foot_sliding_cm": wmean("foot_sliding_cm"),
        "planted_drift_mm": wmean("planted_drift_mm"),
        "planted_drift_max_mm": max(r["planted_drift_max_mm"] for r in rows),
        "keyword_lines": sum(r["keyword_lines"] for r in rows),
        "gesture_acc": wmean("gesture_acc", "keyword_lines"),
        "gesture_acc_shuffled": wmean("gesture_acc_shuffled", "keyword_lines"),
        "gesture_acc_next_song_lyrics": float(np.mean(cross)) if cross else None,
        "gesture_acc_noisy_5deg": wmean("gesture_acc_noisy", "keyword_lines"),
        "gesture_chance": 1.0 / 8.0,
        "librosa_lag_frames": float(np.median([r["librosa_lag_frames"] for r in rows])),
        "librosa_within2": wmean("librosa_within2"),
        "librosa_octave_errors": sum(not (0.75 < r["librosa_tempo_ratio"] < 1.33) for r in rows),
        "generation_wall_s": gen_wall,
        "minutes_per_hour": gen_wall / 60.0 / max(audio_h, 1e-9),
        "workers": args.workers,
    }
    result = {
        "aggregate": agg,
        "songs": rows,
        "settings": {"hours": args.hours, "seed": args.seed, "workers": args.workers},
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
        },
        "reference": {"aist_gt_pfc": 1.332, "aist_gt_bas": 0.2374},
    }
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp_json:
        tmp_json.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")

    def f(x, nd=3) -> str:
        return "-" if x is None else f"{x:.{nd}f}"

    print(f"\nLMD-Synth benchmark: {agg['songs']} songs, {audio_h:.3f} h audio, seed {args.seed}")
    print(f"{'metric':44s} value")
    for label, key, nd in (
        ("BAS vs known beats (music beats, Bailando)", "bas_music_known", 3),
        ("BAS vs known beats (motion beats, EDGE)", "bas_motion_known", 3),
        ("BAS vs librosa beats (music beats)", "bas_music_librosa", 3),
        ("PFC per song (AIST++ GT 1.332)", "pfc_song", 4),
        ("PFC over 5 s clips", "pfc_clips", 4),
        ("foot sliding, cm per planted frame", "foot_sliding_cm", 4),
        ("planted-foot drift, mm per frame (mean)", "planted_drift_mm", 5),
        ("planted-foot drift, mm per frame (max)", "planted_drift_max_mm", 5),
        ("gesture accuracy, own output", "gesture_acc", 3),
        ("gesture accuracy, gestures shuffled", "gesture_acc_shuffled", 3),
        ("gesture accuracy, next song's lyrics", "gesture_acc_next_song_lyrics", 3),
        ("gesture accuracy, +5 deg rotation noise", "gesture_acc_noisy_5deg", 3),
        ("librosa lag vs MIDI beats, frames", "librosa_lag_frames", 2),
        ("librosa beats within 2 frames (lag removed)", "librosa_within2", 3),
        ("generation, minutes per hour of audio", "minutes_per_hour", 2),
    ):
        print(f"{label:44s} {f(agg[key], nd)}")
    print(
        f"(keyword lines: {agg['keyword_lines']}, workers: {args.workers}, cpus: {os.cpu_count()}) -> {path}"
    )
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
