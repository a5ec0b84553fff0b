"""Benchmark: a 30 s excerpt of a long recording against the same 30 s as its own file, end to end.

The pipeline (the bundled model, default sampler and settings) generates a dance for
``--seconds`` (30) of music starting in the middle of a recording of at least 4 minutes:

* ``excerpt``: ``pipe(path, start=..., duration=...)``: decodes only the excerpt plus the
  music context around it (``justlmd.lmd_dataset.core.music.EXCERPT_CONTEXT_S`` = 10 s each side; Ogg, FLAC
  and WAV seek exactly) and computes the music features on that window;
* ``own file``: the same samples written to a file of their own (same container), from 0 s;
* ``whole-song features``: what the pipeline did before: the whole file decoded and the music
  features computed on the whole song, then sliced (``context=None``), for reference.

Each case is timed once after a warm-up (``--repeats`` for more; the median is shown); the
table gives wall seconds, how much audio was decoded and analysed, and the ratio to
``own file`` (target: excerpt <= 1.15x). A second table compares the excerpt's music features
with the whole song's inside the span, for both recipes (max |difference| per column group,
share of beats and onset peaks found at the same frames).

The recording is the longest ``data/music/train/*.ogg`` of at least 4 minutes (or ``--audio``);
without one, a 4-minute LMD-Synth song is rendered (needs fluidsynth) and used as a WAV, and
when that fails too, the benchmark says so and stops. Results go to
``benchmarks/results/excerpt.json``.

    python benchmarks/bench_excerpt.py            # 30 s excerpt
    python benchmarks/bench_excerpt.py --quick    # 10 s excerpt, no feature table for beat41
"""

from __future__ import annotations

import argparse
import glob
import json
import statistics
import sys
import tempfile
import time
import warnings
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from _machine import MachineProbe  # noqa: E402

BUNDLED = REPO / "pipelines" / "pretrained" / "lmd-synth-tiny"
MIN_SECONDS = 240.0


def find_recording(explicit: str | None, tmp: Path) -> tuple[Path, str]:
    """(a recording of >= 4 min, where it came from)."""
    import soundfile as sf

    if explicit:
        return Path(explicit), "--audio"
    found = []
    for f in glob.glob(str(REPO / "data" / "music" / "train" / "*.ogg")):
        try:
            found.append((sf.info(f).duration, f))
        except Exception:  # unreadable files are not candidates
            continue
    long = sorted(d_f for d_f in found if d_f[0] >= MIN_SECONDS)
    if long:
        return Path(long[-1][1]), "data/music/train (longest >= 4 min)"
    try:  # a rendered LMD-Synth song instead
        from justlmd.lmd_dataset.synth import music as synth_music
        from justlmd.lmd_dataset.synth.generate import synthesize

        path = tmp / "lmd_synth_240s.wav"
        synth_music.render_song(synthesize(11, MIN_SECONDS + 10).plan, path)
        return path, "rendered LMD-Synth song (no real recording of >= 4 min found)"
    except Exception as exc:
        raise SystemExit(f"bench_excerpt: no recording of >= 4 min and no LMD-Synth render ({exc})") from exc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=30.0, help="excerpt length (default 30)")
    p.add_argument("--quick", action="store_true", help="10 s excerpt; feature table for edge35 only")
    p.add_argument("--audio", default=None, help="recording to use (default: see above)")
    p.add_argument("--model", type=Path, default=BUNDLED, help=f"pipeline folder (default {BUNDLED})")
    p.add_argument("--repeats", type=int, default=1, help="timed runs per case (median shown)")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "excerpt.json")
    args = p.parse_args(argv)
    if args.quick:
        args.seconds = 10.0

    import soundfile as sf
    import torch

    from justlmd.lmd_dataset import music as M
    from justlmd.pipelines.pipeline_lmd import LMDPipeline, load_pipeline

    torch.set_num_threads(args.threads)
    probe = MachineProbe()
    with tempfile.TemporaryDirectory(prefix="bench-excerpt-") as tmp_dir:
        tmp = Path(tmp_dir)
        song, origin = find_recording(args.audio, tmp)
        info = sf.info(str(song))
        total = info.frames / info.samplerate
        start = round(total / 2 * M.FPS) / M.FPS  # the middle, on the 30 fps grid
        data, sr = sf.read(str(song), dtype="float32", always_2d=True)
        a, b = int(round(start * sr)), int(round((start + args.seconds) * sr))
        own = tmp / f"excerpt{song.suffix}"
        sf.write(str(own), data[a:b], sr, format=info.format, subtype=info.subtype)
        del data

        pipe = load_pipeline(args.model)
        pipe.set_progress_bar_config(disable=True)
        recipe = pipe.music_recipe

        def whole_song_features(*a, **k):
            return LMDPipeline.encode_conditions(pipe, *a, **{**k, "context": None})

        cases = {
            "excerpt": (
                lambda: pipe(str(song), start=start, duration=args.seconds),
                args.seconds + 2 * M.EXCERPT_CONTEXT_S,
            ),
            "own file": (lambda: pipe(str(own), start=0.0, duration=args.seconds), args.seconds),
            "whole-song features": (
                lambda: pipe(
                    {"array": M.load_audio(song)[0], "sampling_rate": sr, "path": str(song)},
                    start=start,
                    duration=args.seconds,
                ),
                total,
            ),
        }
        rows = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pipe(str(own), start=0.0, duration=min(args.seconds, 5.0), num_inference_steps=2)  # warm-up
            for name, (fn, analysed) in cases.items():
                if name == "whole-song features":
                    pipe.encode_conditions = whole_song_features  # the previous behaviour
                times = []
                for _ in range(args.repeats):
                    t = time.perf_counter()
                    fn()
                    times.append(time.perf_counter() - t)
                if name == "whole-song features":
                    del pipe.encode_conditions
                rows.append(
                    {
                        "case": name,
                        "wall_s": statistics.median(times),
                        "runs": times,
                        "audio_analysed_s": min(analysed, total),
                    }
                )
        base = next(r["wall_s"] for r in rows if r["case"] == "own file")
        for r in rows:
            r["ratio_to_own_file"] = r["wall_s"] / base

        # the excerpt's features against the whole song's, inside the span
        agreement = []
        y, ysr = M.load_audio(song, mono=False)
        n = int(round(args.seconds * M.FPS))
        groups = {"ONSET_ENV": M.ONSET_ENV, "MFCC": M.MFCC, "CHROMA": M.CHROMA}
        extra = {
            "BEAT_PHASE": M.BEAT_PHASE,
            "BAR_PHASE": M.BAR_PHASE,
            "ONSET_SMOOTH": M.ONSET_SMOOTH,
            "TEMPO": M.TEMPO,
        }
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for rec in ["edge35"] if args.quick else ["edge35", "beat41"]:
                whole = M.music_features_at(y, ysr, start, n, recipe=rec)
                part = M.music_features_at(y, ysr, start, n, recipe=rec, context=M.EXCERPT_CONTEXT_S)
                d = np.abs(part - whole)
                row = {"recipe": rec}
                for g, sl in {**groups, **(extra if rec == "beat41" else {})}.items():
                    row[g] = float(d[:, sl].max())
                for g, sl in (("BEAT", M.BEAT), ("ONSET_PEAK", M.ONSET_PEAK)):
                    x, w = part[:, sl.start] > 0.5, whole[:, sl.start] > 0.5
                    row[f"{g}_shared"] = float((x & w).sum() / max(1, (x | w).sum()))
                agreement.append(row)
        del y

    print(
        f"\nExcerpt benchmark: {args.seconds:g} s from {start:.1f} s of {song.name} ({total / 60:.1f} min, "
        f"{info.format} {info.samplerate} Hz; {origin}); model {args.model.name} ({recipe}), default settings, "
        f"{args.threads} torch threads\n"
    )
    print(f"| {'case':22s} | {'seconds':>8s} | {'audio analysed s':>16s} | {'x own file':>10s} |")
    print(f"|{'-' * 24}|{'-' * 10}|{'-' * 18}|{'-' * 12}|")
    for r in rows:
        print(
            f"| {r['case']:22s} | {r['wall_s']:8.2f} | {r['audio_analysed_s']:16.1f} | {r['ratio_to_own_file']:10.2f} |"
        )
    ex = next(r for r in rows if r["case"] == "excerpt")
    print(f"target: excerpt <= 1.15x own file -> {ex['ratio_to_own_file']:.2f}x "
          f"({'met' if ex['ratio_to_own_file'] <= 1.15 else 'MISSED'})")  # fmt: skip
    print("\nMusic features of the excerpt (context ±10 s) against the whole song's, inside the span:")
    print(
        "| recipe | ONSET_ENV | MFCC | CHROMA | beats shared | onset peaks shared | beat41 phases / smooth / tempo |"
    )
    print("|---|---:|---:|---:|---:|---:|---|")
    for a in agreement:
        b41 = (
            f"{max(a['BEAT_PHASE'], a['BAR_PHASE']):.3g} / {a['ONSET_SMOOTH']:.3g} / {a['TEMPO']:.3g}"
            if a["recipe"] == "beat41"
            else ""
        )
        print(
            f"| {a['recipe']} | {a['ONSET_ENV']:.3g} | {a['MFCC']:.3g} | {a['CHROMA']:.3g} | "
            f"{a['BEAT_shared']:.0%} | {a['ONSET_PEAK_shared']:.0%} | {b41} |"
        )
    print(
        "(max |difference| in feature units; shared = frames with a beat / peak in both over frames with one in either)"
    )
    print(probe.summary())
    result = {
        "benchmark": "excerpt",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "quick": args.quick,
        "recording": {"path": str(song), "origin": origin, "seconds": total, "format": info.format},
        "excerpt": {"start_s": start, "seconds": args.seconds, "context_s": M.EXCERPT_CONTEXT_S},
        "model": str(args.model),
        "music_recipe": recipe,
        "machine": probe.info(torch=torch.__version__, torch_threads=torch.get_num_threads()),
        "rows": rows,
        "feature_agreement": agreement,
    }
    from justlmd.lmd_dataset.core.io_utils import atomic_path

    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp_json:
        tmp_json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
