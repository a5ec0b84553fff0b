"""LMD-Synth benchmark: generate a small set and measure what it claims.

    OMP_NUM_THREADS=1 python benchmarks/bench_synth.py [--hours 0.25] [--seed 123] [--workers 2]
        [--jitter-songs 12]

Reports, over the generated songs (read back from ``smplfull.json`` exactly as the builder does):

* beat lock (PLV, ``../shared/DESIGN.md`` §6, ``justlmd.lmd_dataset.core.metrics.beat_lock``): the
  phase-locking value of the motion beats (``justlmd.lmd_dataset.core.metrics.motion_beat_frames``: local
  minima of the σ = 5 frames smoothed mean joint speed) inside the song's own beat grid, beside the same dance against every other
  song's grid (the mismatched baseline) and their ratio;
* BAS against the known beats (``synth.json``), Bailando's direction (mean over music beats) and
  the motion direction (FACT's averaging over motion beats with Bailando's beat detector, not
  FACT's exact score), beside Bailando's against other songs' beats, and
  Bailando's against librosa's beats of the audio (``justlmd.lmd_dataset.core.music.beat_frames``);
* PFC (EDGE's physical foot contact, ``justlmd.lmd_dataset.core.metrics``) per song and averaged over 5 s
  clips as EDGE reports it (AIST++ ground truth: 1.332);
* foot sliding: ``justlmd.lmd_dataset.core.metrics.foot_sliding`` (cm per planted frame, contacts by the 1 cm
  per frame speed rule) and the horizontal drift of the feet on the frames the generator planted;
* the floor after the read-back (levelling a tilted camera): the 10th percentile of the lowest
  foot joint per frame, cm (0 = levelled and grounded);
* lyric-gesture accuracy on the generator's own output, per keyword and over all, with the keyword
  lines' gestures shuffled (20 permutations per song), with the lyrics of the next song, and on
  the motion with noise added (smooth 5 deg rotation noise on every joint, like a model's
  imprecision);
* the same dance measures on "recording-like" plans (no audio): the MIDI plans' beat grids
  replaced by jittered, drifting grids at 70-200 BPM with a random loudness curve, as the lead's
  real-recording plans will have (``--jitter-songs``);
* librosa's beats vs the known ones (median lag, share within 2 frames after removing it);
* generation speed: minutes of data (audio) per minute of wall time, with the workers used.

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

    from justlmd.lmd_dataset.core.motion import smpl_to_joints

    poses = motion.poses.astype(np.float64).reshape(-1, 24, 3)
    noise = gaussian_filter1d(rng.standard_normal(poses.shape), sigma=9.0, axis=0)
    noise *= np.radians(deg) / max(float(noise.std()), 1e-9)
    noise[:, 0] = 0.0  # keep the global orientation
    return smpl_to_joints((poses + noise).reshape(-1, 72), motion.trans.astype(np.float64))


def _per_keyword(joints: np.ndarray, lines: list[dict], t0: float, counts: dict, hits: dict) -> None:
    """Add one song's keyword lines (``counts``) and correctly performed ones (``hits``)."""
    from justlmd.lmd_dataset.core import gestures
    from justlmd.lmd_dataset.core.metrics import lyric_gesture_accuracy

    for kw in gestures.KEYWORDS:
        n = sum(ln["gesture"] == kw for ln in lines)
        if n == 0:
            continue
        acc = lyric_gesture_accuracy(joints, lines, t0=t0, keywords=[kw])
        if acc is None:
            continue
        counts[kw] = counts.get(kw, 0) + n
        hits[kw] = hits.get(kw, 0.0) + acc * n


def _sync_rows(joints_all: list, grids: list) -> list[dict]:
    """Beat lock and BAS of every dance against its own grid and every other song's grid."""
    from justlmd.lmd_dataset import metrics

    def lock(j: np.ndarray, g: np.ndarray) -> float | None:
        v = metrics.beat_lock(j, g)
        return None if not np.isfinite(v) else float(v)

    out = []
    for i, j in enumerate(joints_all):
        mb = metrics.motion_beat_frames(j)
        n = len(j)
        own_g = grids[i]
        inside = own_g[(own_g >= 0) & (own_g < n)]
        others_lock, others_bas = [], []
        for k, g in enumerate(grids):
            if k == i:
                continue
            lk = lock(j, g)
            if lk is not None:
                others_lock.append(lk)
            gi = g[(g >= 0) & (g < n)]
            if len(gi):
                others_bas.append(metrics.beat_align_score(j, gi))
        out.append(
            {
                "lock_own": lock(j, own_g),
                "lock_other": float(np.mean(others_lock)) if others_lock else None,
                "bas_own": metrics.beat_align_score(j, inside),
                "bas_own_motion": metrics.beat_align_score(j, inside, direction="motion"),
                "bas_other": float(np.mean(others_bas)) if others_bas else None,
                "motion_beats_per_s": len(mb) / (n / 30.0),
            }
        )
    return out


def _jittered_set(n: int, seed: int) -> dict:
    """Recording-like plans (jittered drifting grids, 70-200 BPM, loudness curves), danced
    without audio: beat sync, feet and gestures."""
    import dataclasses

    from scipy.ndimage import gaussian_filter1d

    from justlmd.lmd_dataset import metrics
    from justlmd.lmd_dataset.core.motion import smpl_to_joints
    from justlmd.lmd_dataset.synth import music
    from justlmd.lmd_dataset.synth.dance import choreograph
    from justlmd.lmd_dataset.synth.lyrics import write_lyrics

    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x317]))
    joints_all, grids, lines_all, t0s, tempos = [], [], [], [], []
    counts: dict = {}
    hits: dict = {}
    feet = []
    for i in range(n):
        tempo = float(np.round(70.0 + 130.0 * i / max(1, n - 1) + rng.uniform(-3, 3), 1))
        tempo = float(np.clip(tempo, 70.0, 200.0))
        plan = music.plan_song(rng, float(rng.uniform(45, 90)), tempo=float(np.clip(tempo, 80, 160)))
        k = np.arange(plan.num_beats + 1)
        spb = 60.0 / tempo
        drift = np.cumsum(0.05 * spb * np.sin(2 * np.pi * k / rng.uniform(24, 48) + rng.uniform(0, 6)))
        grid = plan.lead_in + k * spb + 0.3 * drift + rng.normal(0.0, 0.010, len(k))
        grid = np.maximum.accumulate(grid + 1e-4 * k)
        energy = np.clip(gaussian_filter1d(rng.uniform(0, 1, len(k)), 6) * 2.5 - 0.75, 0.0, 1.0)
        plan = dataclasses.replace(plan, tempo=tempo, beat_grid=grid, energy=energy, source="recording")
        lines = write_lyrics(plan, rng)
        res = choreograph(plan, lines, rng)
        j = np.asarray(smpl_to_joints(res.poses, res.trans), dtype=np.float64)
        ld = [ln.to_dict() for ln in lines]
        _per_keyword(j, ld, res.t0, counts, hits)
        joints_all.append(j)
        grids.append((grid - res.t0) * 30.0)
        lines_all.append(ld)
        t0s.append(res.t0)
        tempos.append(tempo)
        feet.append((metrics.foot_sliding(j), metrics.physical_foot_contact(j)))
    sync = _sync_rows(joints_all, grids)
    for r, t in zip(sync, tempos):
        r["tempo"] = t
    total = sum(counts.values())
    return {
        "songs": n,
        "sync": sync,
        "lock_own": float(np.mean([r["lock_own"] for r in sync])),
        "lock_other": float(np.mean([r["lock_other"] for r in sync])),
        "bas_own": float(np.mean([r["bas_own"] for r in sync])),
        "bas_other": float(np.mean([r["bas_other"] for r in sync])),
        "foot_sliding_cm": float(np.mean([f[0] for f in feet])),
        "pfc_song": float(np.mean([f[1] for f in feet])),
        "gesture_acc": float(sum(hits.values()) / total) if total else None,
        "per_keyword": {kw: {"lines": counts[kw], "acc": hits[kw] / counts[kw]} for kw in counts},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=0.25)
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--jitter-songs", type=int, default=12, help="recording-like plans (0: skip)")
    ap.add_argument("--out", default=None, help="keep the generated set here (default: a temp folder)")
    ap.add_argument("--json", default=str(REPO / "benchmarks" / "results" / "synth.json"))
    args = ap.parse_args(argv)

    import soundfile as sf

    from justlmd.lmd_dataset import metrics
    from justlmd.lmd_dataset.core import gestures
    from justlmd.lmd_dataset.core.easymocap import load_smplfull
    from justlmd.lmd_dataset.core.io_utils import atomic_path
    from justlmd.lmd_dataset.core.metrics import lyric_gesture_accuracy
    from justlmd.lmd_dataset.core.motion import smplfit_to_motion
    from justlmd.lmd_dataset.core.music import beat_frames
    from justlmd.lmd_dataset.synth.generate import GENERATOR_VERSION, generate_dataset, synthesize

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
    joints_all, truths, grids = [], [], []
    counts: dict = {}
    hits: dict = {}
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
            shuffled.append(lyric_gesture_accuracy(j, lines, t0=t["t0"]))
        _per_keyword(j, t["lines"], t["t0"], counts, hits)
        # The whole grid (one beat past the last bar too) in motion frames.
        beats_s = np.asarray(t["beats"], dtype=np.float64)
        full = np.append(beats_s, beats_s[-1] + (beats_s[-1] - beats_s[-2]))
        grids.append((full - t["t0"]) * 30.0)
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
                "floor_p10_cm": float(np.percentile(j[:, [7, 8, 10, 11], 1].min(axis=1), 10) * 100.0),
                "keyword_lines": len(kw),
                "gesture_acc": lyric_gesture_accuracy(j, t["lines"], t0=t["t0"]),
                "gesture_acc_shuffled": float(np.mean([a for a in shuffled if a is not None]))
                if kw
                else None,
                "gesture_acc_noisy": lyric_gesture_accuracy(
                    _noisy_joints(motion, rng), t["lines"], t0=t["t0"]
                ),
                "librosa_lag_frames": lag,
                "librosa_within2": float(np.mean(np.abs(nearest - lag) <= 2.0)),
                "librosa_tempo_ratio": float(np.median(np.diff(det)) / (1800.0 / t["tempo"])),
            }
        )
        joints_all.append(j)
        truths.append(t)
    for r, sync in zip(rows, _sync_rows(joints_all, grids)):
        r.update(sync)
    # Lyrics of the next song laid over each motion (lines permuted between songs).
    cross = []
    for i, j in enumerate(joints_all):
        other = truths[(i + 1) % len(truths)]
        a = lyric_gesture_accuracy(j, other["lines"], t0=other["t0"])
        if a is not None and len(truths) > 1:
            cross.append(a)

    def wmean(key: str, weight: str = "seconds") -> float | None:
        vals = [(r[key], r[weight]) for r in rows if r.get(key) is not None and r[weight]]
        if not vals:
            return None
        v, w = np.array(vals, dtype=np.float64).T
        return float((v * w).sum() / w.sum())

    per_keyword = {
        kw: {"lines": counts[kw], "acc": hits[kw] / counts[kw]} for kw in gestures.KEYWORDS if kw in counts
    }
    agg = {
        "generator": GENERATOR_VERSION,
        "songs": len(rows),
        "audio_hours": audio_h,
        "motion_hours": sum(r["seconds"] for r in rows) / 3600.0,
        "tempo_min": min(r["tempo"] for r in rows),
        "tempo_max": max(r["tempo"] for r in rows),
        "lock_own": wmean("lock_own"),
        "lock_other": wmean("lock_other"),
        "bas_music_known": wmean("bas_music_known"),
        "bas_music_other": wmean("bas_other"),
        "bas_motion_known": wmean("bas_motion_known"),
        "bas_music_librosa": wmean("bas_music_librosa"),
        "motion_beats_per_s": wmean("motion_beats_per_s"),
        "pfc_song": wmean("pfc_song"),
        "pfc_clips": wmean("pfc_clips"),
        "foot_sliding_cm": wmean("foot_sliding_cm"),
        "planted_drift_mm": wmean("planted_drift_mm"),
        "planted_drift_max_mm": max(r["planted_drift_max_mm"] for r in rows),
        "floor_p10_cm_worst": max(abs(r["floor_p10_cm"]) for r in rows),
        "keyword_lines": sum(r["keyword_lines"] for r in rows),
        "gesture_acc": wmean("gesture_acc", "keyword_lines"),
        "gesture_acc_min_keyword": min(v["acc"] for v in per_keyword.values()) if per_keyword else None,
        "gesture_acc_shuffled": wmean("gesture_acc_shuffled", "keyword_lines"),
        "gesture_acc_next_song_lyrics": float(np.mean(cross)) if cross else None,
        "gesture_acc_noisy_5deg": wmean("gesture_acc_noisy", "keyword_lines"),
        "gesture_chance": 1.0 / len(gestures.KEYWORDS),
        "librosa_lag_frames": float(np.median([r["librosa_lag_frames"] for r in rows])),
        "librosa_within2": wmean("librosa_within2"),
        "librosa_octave_errors": sum(not (0.75 < r["librosa_tempo_ratio"] < 1.33) for r in rows),
        "generation_wall_s": gen_wall,
        "minutes_per_hour": gen_wall / 60.0 / max(audio_h, 1e-9),
        "data_minutes_per_minute": audio_h * 60.0 / max(gen_wall / 60.0, 1e-9),
        "workers": args.workers,
    }
    jit = _jittered_set(args.jitter_songs, args.seed) if args.jitter_songs > 0 else None
    result = {
        "aggregate": agg,
        "per_keyword": per_keyword,
        "jittered": jit,
        "songs": rows,
        "settings": {
            "hours": args.hours,
            "seed": args.seed,
            "workers": args.workers,
            "jitter_songs": args.jitter_songs,
        },  # fmt: skip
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

    ratio = None if not agg["lock_other"] else agg["lock_own"] / agg["lock_other"]
    print(
        f"\nLMD-Synth benchmark ({GENERATOR_VERSION}): {agg['songs']} MIDI songs "
        f"({agg['tempo_min']:.0f}-{agg['tempo_max']:.0f} BPM), {audio_h:.3f} h audio, seed {args.seed}"
    )
    print(f"{'metric':50s} value")
    for label, key, nd in (
        ("beat lock (PLV) vs own beats", "lock_own", 3),
        ("beat lock (PLV) vs other songs' beats", "lock_other", 3),
        ("BAS vs own beats (music beats, Bailando)", "bas_music_known", 3),
        ("BAS vs other songs' beats (music beats)", "bas_music_other", 3),
        ("BAS vs own beats (motion beats, Bailando detector)", "bas_motion_known", 3),
        ("BAS vs librosa beats (music beats)", "bas_music_librosa", 3),
        ("motion beats per second", "motion_beats_per_s", 2),
        ("PFC per song (AIST++ GT 1.332)", "pfc_song", 4),
        ("PFC over 5 s clips", "pfc_clips", 4),
        ("foot sliding, cm per planted frame", "foot_sliding_cm", 4),
        ("planted-foot drift, mm per frame (mean)", "planted_drift_mm", 5),
        ("planted-foot drift, mm per frame (max)", "planted_drift_max_mm", 5),
        ("floor after read-back, |p10| cm (worst song)", "floor_p10_cm_worst", 3),
        ("gesture accuracy, own output", "gesture_acc", 3),
        ("gesture accuracy, worst keyword", "gesture_acc_min_keyword", 3),
        ("gesture accuracy, gestures shuffled", "gesture_acc_shuffled", 3),
        ("gesture accuracy, next song's lyrics", "gesture_acc_next_song_lyrics", 3),
        ("gesture accuracy, +5 deg rotation noise", "gesture_acc_noisy_5deg", 3),
        ("librosa lag vs MIDI beats, frames", "librosa_lag_frames", 2),
        ("librosa beats within 2 frames (lag removed)", "librosa_within2", 3),
        ("generation, minutes of data per minute", "data_minutes_per_minute", 1),
    ):
        print(f"{label:50s} {f(agg[key], nd)}")
    print(f"{'beat lock own / other':50s} {f(ratio, 1)}x")
    print(f"\nper keyword (own output, MIDI set{' | recording-like set' if jit else ''}):")
    for kw in gestures.KEYWORDS:
        a = per_keyword.get(kw)
        b = jit["per_keyword"].get(kw) if jit else None
        left = f"{a['acc'] * 100:6.1f} % of {a['lines']:3d}" if a else "      -       "
        right = f" | {b['acc'] * 100:6.1f} % of {b['lines']:3d}" if b else ""
        print(f"  {kw:8s} {left}{right}")
    if jit:
        jr = jit["lock_own"] / jit["lock_other"] if jit["lock_other"] else None
        print(f"\nrecording-like plans (jittered grids, 70-200 BPM, loudness curves): {jit['songs']} songs")
        print(f"  beat lock own {f(jit['lock_own'])}  other {f(jit['lock_other'])}  ratio {f(jr, 1)}x")
        print(f"  BAS own {f(jit['bas_own'])}  other {f(jit['bas_other'])}")
        print(f"  foot sliding {f(jit['foot_sliding_cm'], 4)} cm/planted frame, PFC {f(jit['pfc_song'], 4)}, "
              f"gesture accuracy {f(jit['gesture_acc'])}")  # fmt: skip
        print("  per song: " + ", ".join(f"{r['tempo']:.0f} BPM {r['lock_own']:.2f}" for r in jit["sync"]))
    print(
        f"(keyword lines: {agg['keyword_lines']}, workers: {args.workers}, cpus: {os.cpu_count()}) -> {path}"
    )
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
