"""Benchmark: does the dance follow real music? Models side by side on the same songs.

Two parts, each printed as a table (and written to ``--out`` as JSON):

1. **Real recordings with exact beat grids** (``--music-test``, default ``data/music/test``:
   one folder per song with its audio and a ``beats.json`` from the song's rhythm-game chart,
   see ``scripts/fetch_music.sh``; never trained on). For every model, a music-only dance of
   ``--seconds`` s from an excerpt of each song, and per song:

   * motion beats per second (local minima of the σ = 5 smoothed mean joint speed) beside the
     song's beats per second;
   * beat lock (PLV, ``justlmd.lmd_dataset.core.metrics.beat_lock``) to the song's own chart grid over the
     excerpt, and the mean lock of the same dance to the other songs' grids (their own
     excerpts' clocks) — the baseline of no locking;
   * BAS (Bailando direction) against the own and the other songs' beats.

   A row ``LMD-Synth dancer`` shows the synthetic dancer of ``justlmd.lmd_dataset.synth`` choreographed
   on the beats *estimated* from the audio (``justlmd.lmd_dataset.synth.recording``), scored against the
   exact grid: the ceiling the training data sets.

2. **LMD-Synth** (``--synth-data``, optional; several folders allowed, e.g. the test split and a
   fresh-seed set): ``justlmd.pipelines.evaluation.evaluate`` per model — FID_k, FID_g, BAS, PFC, foot
   sliding, beat lock, lyric-gesture accuracy with lyrics and music only, beside the ground
   truth.

    python benchmarks/bench_quality.py --model today=/tmp/old-model --model new=runs/x/pipeline \\
        --synth-data data/lmd-synth2 --out benchmarks/results/quality.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def load_test_songs(root: Path) -> list[dict]:
    """Songs of the reserved real-recording test set: id, audio path, exact beats (s)."""
    songs = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        bj = d / "beats.json"
        if not bj.is_file():
            continue
        grid = json.loads(bj.read_text(encoding="utf-8"))
        audio = [p for p in sorted(d.iterdir()) if p.suffix.lower() in (".wav", ".ogg", ".mp3", ".flac")]
        if not audio:
            continue
        songs.append(
            {"id": d.name, "audio": audio[0], "beats": np.asarray(grid["beats"], dtype=np.float64),
             "tempo": float(grid.get("tempo") or 0.0)}
        )  # fmt: skip
    return songs


def excerpt_start(beats: np.ndarray, duration: float, seconds: float) -> float:
    """Start of the excerpt: a quarter into the charted part, so that it is inside the song."""
    first, last = float(beats[0]), float(beats[-1])
    start = first + 0.25 * max(0.0, (last - first) - seconds)
    return float(max(0.0, min(start, duration - seconds)))


def score(joints: np.ndarray, own: np.ndarray, others: list[np.ndarray]) -> dict:
    """Beat figures of one dance: ``own`` and ``others`` are beat grids in frames of the dance."""
    from justlmd.lmd_dataset.core.metrics import beat_align_score, beat_lock, motion_beat_frames

    n = joints.shape[0]

    def inside(b):
        return b[(b >= 0) & (b < n)]

    locks = [beat_lock(joints, b) for b in others if inside(b).size >= 2]
    bas_o = [beat_align_score(joints, np.round(inside(b))) for b in others if inside(b).size]
    return {
        "motion_beats_per_s": float(len(motion_beat_frames(joints)) / (n / 30.0)),
        "music_beats_per_s": float(inside(own).size / (n / 30.0)),
        "beat_lock": beat_lock(joints, own),
        "beat_lock_other": float(np.nanmean(locks)) if locks else float("nan"),
        "bas": beat_align_score(joints, np.round(inside(own))),
        "bas_other": float(np.mean(bas_o)) if bas_o else float("nan"),
    }


def _path_steps(spec: str, steps: int | None) -> tuple[str, int | None]:
    """``PATH`` or ``PATH@STEPS`` (per-model sampler steps; else ``--steps``, else the model's own)."""
    path, at, n = spec.rpartition("@")
    if at and n.isdigit():
        return path, int(n)
    return spec, steps


def real_music_part(
    models: dict[str, str], songs: list[dict], seconds: float, seed: int, steps: int | None
) -> dict:
    import torch

    from justlmd.lmd_dataset.core.music import load_audio
    from justlmd.pipelines import LMDPipeline

    audio = {}
    spans = {}
    for s in songs:
        y, sr = load_audio(s["audio"])
        audio[s["id"]] = (y, sr)
        start = excerpt_start(s["beats"], y.shape[0] / sr, seconds)
        spans[s["id"]] = start
    grids = {s["id"]: (s["beats"] - spans[s["id"]]) * 30.0 for s in songs}
    out: dict = {
        "songs": {s["id"]: {"tempo": s["tempo"], "start": spans[s["id"]]} for s in songs},
        "rows": {},
    }
    for name, spec in models.items():
        path, n_steps = _path_steps(spec, steps)
        pipe = LMDPipeline.from_pretrained(path)
        pipe.set_progress_bar_config(disable=True)
        per = {}
        t0 = time.perf_counter()
        for i, s in enumerate(songs):
            y, sr = audio[s["id"]]
            res = pipe(
                y, None, sampling_rate=sr, start=spans[s["id"]], duration=seconds, output_type="joints",
                num_inference_steps=n_steps, generator=torch.Generator().manual_seed(seed + i),
            )  # fmt: skip
            j = np.asarray(res.joints[0], dtype=np.float64)
            per[s["id"]] = score(j, grids[s["id"]], [g for k, g in grids.items() if k != s["id"]])
        out["rows"][name] = {"per_song": per, "seconds": time.perf_counter() - t0, "path": str(path)}
    # The synthetic dancer on the estimated beats, scored against the exact grid.
    per = {}
    for s in songs:
        j = dancer_on_recording(s["audio"], spans[s["id"]], seconds, seed)
        if j is not None:
            per[s["id"]] = score(j, grids[s["id"]], [g for k, g in grids.items() if k != s["id"]])
    out["rows"]["LMD-Synth dancer"] = {"per_song": per}
    return out


def dancer_on_recording(path: Path, start: float, seconds: float, seed: int) -> np.ndarray | None:
    """Joints of the LMD-Synth dancer choreographed to a recording's estimated beats, cut to the
    excerpt ``[start, start + seconds)`` (None when the recording is unusable)."""
    from justlmd.lmd_dataset.synth.generate import synthesize
    from justlmd.lmd_dataset.synth.recording import UnusableRecording

    try:
        song = synthesize(seed, 0.0, recording=path)
    except UnusableRecording:
        return None
    j = song.motion.joints()
    a = int(round((start - song.dance.t0) * 30))
    if a < 0 or a + int(seconds * 30) > j.shape[0]:
        return None
    return np.asarray(j[a : a + int(seconds * 30)], dtype=np.float64)


def summarise(rows: dict) -> dict:
    keys = ("motion_beats_per_s", "music_beats_per_s", "beat_lock", "beat_lock_other", "bas", "bas_other")
    out = {}
    for name, r in rows.items():
        vals = list(r["per_song"].values())
        out[name] = {k: float(np.nanmean([v[k] for v in vals])) if vals else float("nan") for k in keys}
        out[name]["songs"] = len(vals)
        bl, blo = out[name]["beat_lock"], out[name]["beat_lock_other"]
        out[name]["lock_ratio"] = bl / blo if blo and np.isfinite(blo) and blo > 0 else float("nan")
    return out


def print_real(summary: dict, part: dict) -> None:
    print("\n## Real recordings (exact chart beats), music-only dances\n")
    print(
        "| system | songs | beat lock own | beat lock other songs | ratio | BAS own | BAS other | motion beats/s | music beats/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, m in summary.items():
        print(
            f"| {name} | {m['songs']} | {m['beat_lock']:.3f} | {m['beat_lock_other']:.3f} | {m['lock_ratio']:.2f}x | "
            f"{m['bas']:.3f} | {m['bas_other']:.3f} | {m['motion_beats_per_s']:.2f} | {m['music_beats_per_s']:.2f} |"
        )
    print("\nPer song (beat lock own / other):\n")
    names = list(part["rows"])
    print("| song | BPM | " + " | ".join(names) + " |")
    print("|---|---|" + "---|" * len(names))
    for sid, info in part["songs"].items():
        cells = []
        for n in names:
            v = part["rows"][n]["per_song"].get(sid)
            cells.append("—" if v is None else f"{v['beat_lock']:.2f} / {v['beat_lock_other']:.2f}")
        print(f"| {sid} | {info['tempo']:.0f} | " + " | ".join(cells) + " |")


def synth_part(models: dict[str, str], data_dirs: list[str], max_seconds: float, steps: int | None) -> dict:
    from justlmd.pipelines import LMDPipeline
    from justlmd.pipelines.evaluation import evaluate

    out = {}
    for d in data_dirs:
        out[d] = {}
        for name, spec in models.items():
            path, n_steps = _path_steps(spec, steps)
            pipe = LMDPipeline.from_pretrained(path)
            r = evaluate(
                pipe,
                d,
                split="test",
                max_seconds=max_seconds,
                num_inference_steps=n_steps,
                show_progress=False,
            )
            out[d][name] = r
    return out


def _f(v) -> str:
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.3f}"


def print_synth(part: dict) -> None:
    keys = (
        "fid_k",
        "fid_g",
        "bas",
        "beat_lock",
        "beat_lock_other",
        "pfc",
        "foot_sliding_cm",
        "gesture_accuracy",
    )
    for d, per_model in part.items():
        first = next(iter(per_model.values()))
        print(
            f"\n## LMD-Synth `{d}` (test split: {first['songs']} songs, {first['segments']} segments of 5 s)\n"
        )
        print("| row | " + " | ".join(keys) + " |")
        print("|---|" + "---|" * len(keys))
        shown_truth = False
        for name, r in per_model.items():
            for row, vals in r["rows"].items():
                if row in ("ground truth", "random"):
                    if shown_truth:
                        continue
                    label = row if row == "ground truth" else "another song's ground truth"
                else:
                    label = f"{name}: {row}"
                print(f"| {label} | " + " | ".join(_f(vals.get(k)) for k in keys) + " |")
            shown_truth = True


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="NAME=PATH[@STEPS]",
        help="pipeline folder (repeat); @STEPS sets that model's sampler steps",
    )
    p.add_argument("--music-test", default="data/music/test", help="reserved real-recording test set")
    p.add_argument("--seconds", type=float, default=30.0, help="excerpt length per song (default 30)")
    p.add_argument(
        "--synth-data", action="append", default=[], help="LMD-Synth folder(s) to evaluate (test split)"
    )
    p.add_argument("--synth-max-seconds", type=float, default=60.0)
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help="sampler steps (default: each model's own: 50 DDIM, or a distilled student's step count)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="write the results as JSON here")
    args = p.parse_args(argv)
    models = {}
    for m in args.model or [
        f"bundled={Path(__file__).resolve().parents[1] / 'pipelines/pretrained/lmd-synth-tiny'}"
    ]:
        name, _, path = m.partition("=")
        models[name] = path or name
    result: dict = {"models": models, "seconds": args.seconds, "steps": args.steps}
    root = Path(args.music_test)
    if root.is_dir():
        songs = load_test_songs(root)
        part = real_music_part(models, songs, args.seconds, args.seed, args.steps)
        summary = summarise(part["rows"])
        result["real_music"] = {**part, "summary": summary}
        print_real(summary, part)
    else:
        print(f"(no real-recording test set at {root}: run scripts/fetch_music.sh)")
    if args.synth_data:
        result["synth"] = synth_part(models, args.synth_data, args.synth_max_seconds, args.steps)
        print_synth(result["synth"])
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
