"""Benchmark: one demo request, click to playable video, with the demo's default settings.

A 15 s dance from a song of about 5 minutes (``--song``; default: a 5-minute file made by
looping one of the reserved real recordings of ``data/music/test``, written to a temporary
folder as Ogg Vorbis like an upload), starting at ``--start`` s, through
``DanceDemo.generate`` exactly as the page's button runs it: reading the upload, the music
features and lyrics, the dance (the demo's default sampler: the distilled student when it is
bundled), the MP4 (mannequin figure), GLB/BVH/NPZ and the timeline plot. Model loading and its
warm-up are excluded (the demo does them at start-up). Reported: the median of ``--repeats``
requests and the demo's own per-stage timings (``DemoResult.timings``).

The time to a *playable* video in the browser adds gradio's transfer of the files on top;
it is not measured here.

    python benchmarks/bench_demo_request.py
    python benchmarks/bench_demo_request.py --sampler "model default"   # the diffusion model, DDIM 50
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from _machine import MachineProbe  # noqa: E402

TARGET_S = 8.0


def five_minute_song(folder: Path, seconds: float) -> Path:
    """A ``seconds``-long Ogg file: a reserved recording looped (real music, an upload's format)."""
    import soundfile

    from justlmd.lmd_dataset.core.music import load_audio

    src = sorted((REPO / "data" / "music" / "test").glob("*/audio.ogg"))
    if not src:
        raise SystemExit(
            "bench_demo_request: no data/music/test/*/audio.ogg (bash scripts/fetch_music.sh), or pass --song"
        )
    y, sr = load_audio(src[0], mono=False)
    y = np.atleast_2d(y)
    reps = int(np.ceil(seconds * sr / y.shape[-1]))
    long = np.concatenate([y] * reps, axis=-1)[:, : int(seconds * sr)]
    out = folder / "five_minutes.ogg"
    # In blocks: libsndfile's Vorbis encoder crashes on one multi-minute write.
    with soundfile.SoundFile(str(out), "w", sr, long.shape[0], format="OGG", subtype="VORBIS") as fh:
        for i in range(0, long.shape[-1], 1 << 15):
            fh.write(long[:, i : i + (1 << 15)].T)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog="\n".join(__doc__.splitlines()[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument(
        "--song", type=Path, default=None, help="audio file (default: a looped 5-minute recording)"
    )
    p.add_argument("--song-seconds", type=float, default=300.0, help="length of the default song (s)")
    p.add_argument("--start", type=float, default=60.0, help="excerpt start (s)")
    p.add_argument("--duration", type=float, default=15.0, help="seconds of dance (default 15)")
    p.add_argument("--sampler", default=None, help="the demo's sampler choice (default: the page's default)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "demo_request.json")
    args = p.parse_args(argv)
    probe = MachineProbe()
    import torch

    from justlmd.demo import app

    with tempfile.TemporaryDirectory(prefix="justlmd-bench-demo-") as tmp:
        song = args.song or five_minute_song(Path(tmp), args.song_seconds)
        t0 = time.perf_counter()
        demo = app.build_demo(output_root=Path(tmp) / "out")
        load_s = time.perf_counter() - t0
        runner = demo.runner
        sampler = args.sampler or (
            app.FAST_SAMPLER if runner.fast_pipe is not None else app.DEFAULT_SCHEDULER
        )
        lyrics = "[01:01.00] wave your hand now\n[01:05.00] jump up high\n[01:09.00] clap your hands"
        runs, stages = [], []
        for r in range(args.repeats):
            t = time.perf_counter()
            res = runner.generate(str(song), lyrics, None, start=args.start, duration=args.duration, seed=r,
                                  scheduler=sampler)  # fmt: skip
            runs.append(time.perf_counter() - t)
            stages.append(res.timings)
            print(f"  request {r + 1}/{args.repeats}: {runs[-1]:.2f} s", flush=True)
        song_seconds = float(__import__("soundfile").info(str(song)).duration)
    med = statistics.median(runs)
    stage_med = {k: statistics.median(s.get(k, 0.0) for s in stages) for k in stages[0]}
    result = {
        "benchmark": "demo_request",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": probe.info(torch=torch.__version__, torch_threads=torch.get_num_threads()),
        "song_seconds": song_seconds,
        "start": args.start,
        "duration": args.duration,
        "sampler": sampler,
        "figure": "mannequin",
        "model_load_s": load_s,
        "runs_s": runs,
        "median_s": med,
        "stages_median_s": stage_med,
        "target_s": TARGET_S,
        "met": med <= TARGET_S,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nDemo request: {args.duration:g} s dance from a {song_seconds:.0f} s song, sampler {sampler!r}")
    print("| stage | median s |\n|---|---:|")
    for k, v in stage_med.items():
        print(f"| {k} | {v:.2f} |")
    print(f"| **click to outputs** | **{med:.2f}** |")
    print(
        f"target <= {TARGET_S:g} s: {'met' if med <= TARGET_S else 'MISSED'}; {probe.summary()}; wrote {args.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
