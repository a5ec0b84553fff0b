"""``justlmd synth``: generate LMD-Synth, a synthetic music + timed-lyrics + dance set.

justlmd synth --out DIR --hours H --seed S [--workers N] [--tiny] [--vocals]
              [--min-seconds 30 --max-seconds 180] [--test-fraction 0.1] [--overwrite]
"""

from __future__ import annotations

import argparse
import os


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder (Songs_Synth/, Songs_Test/, README.md)")
    parser.add_argument("--hours", type=float, default=1.0, help="hours of audio to generate (default 1.0)")
    parser.add_argument("--seed", type=int, default=0, help="seed; the same seed gives byte-identical files")
    parser.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="parallel processes (default: up to 2)",
    )
    parser.add_argument("--tiny", action="store_true", help="3 songs of 30 s (for tests); ignores --hours")
    parser.add_argument(
        "--vocals", action="store_true", help="speak each lyric line over the music (espeak-ng)"
    )
    parser.add_argument("--min-seconds", type=float, default=30.0, help="shortest song, seconds (default 30)")
    parser.add_argument(
        "--max-seconds", type=float, default=180.0, help="longest song, seconds (default 180)"
    )
    parser.add_argument(
        "--test-fraction",
        type=float,
        default=0.1,
        help="share of songs held out in Songs_Test/ (default 0.1)",
    )
    parser.add_argument(
        "--keyword-rate", type=float, default=0.6, help="probability that a lyric line calls for a gesture"
    )
    parser.add_argument("--overwrite", action="store_true", help="replace songs already in --out")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from .generate import generate_dataset

    summary = generate_dataset(
        args.out,
        hours=args.hours,
        seed=args.seed,
        workers=args.workers,
        min_seconds=args.min_seconds,
        max_seconds=args.max_seconds,
        tiny=args.tiny,
        vocals=args.vocals,
        keyword_rate=args.keyword_rate,
        test_fraction=args.test_fraction,
        overwrite=args.overwrite,
        progress=not args.quiet,
    )
    n = len(summary["songs"])
    n_test = sum(s["split"] == "test" for s in summary["songs"])
    hours = summary["seconds"] / 3600.0
    rate = summary["wall_seconds"] / 60.0 / max(hours, 1e-9)
    print(
        f"LMD-Synth: {n} songs ({n - n_test} train/val, {n_test} test), {hours:.3f} h of audio in "
        f"{summary['wall_seconds']:.1f} s ({rate:.1f} min per hour of data) -> {args.out}"
    )
    return 0
