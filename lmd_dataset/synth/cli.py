"""``justlmd synth``: generate LMD-Synth, a synthetic music + timed-lyrics + dance set.

justlmd synth --out DIR [--hours H] [--music DIR] [--aistpp DIR] --seed S [--workers N] [--tiny] [--vocals]
              [--min-seconds 30 --max-seconds 180] [--test-fraction 0.1] [--overwrite]
"""

from __future__ import annotations

import argparse
import os
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder (Songs_Synth/, Songs_Test/, README.md)")
    parser.add_argument(
        "--hours",
        type=float,
        default=None,
        help="hours of MIDI-rendered songs to generate (default 1.0, or 0 with --music; both mix)",
    )
    parser.add_argument(
        "--music",
        metavar="DIR",
        default=None,
        help="also dance to every real recording (wav/ogg/mp3/flac) under DIR, on beats, bars and "
        "sections estimated from the audio; unusable ones are skipped with the reason in manifest.json",
    )
    parser.add_argument(
        "--max-recording-seconds",
        type=float,
        default=240.0,
        help="use at most this many seconds of each recording (default 240)",
    )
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
    parser.add_argument(
        "--aistpp",
        metavar="DIR",
        default=None,
        help="LMD-Synth 3: dance with real AIST++ dancers from this folder (motions/*.npz) instead of the "
        "procedural dancer; credit AIST++ (CC BY 4.0) in anything made from it",
    )
    parser.add_argument(
        "--exclude-dancers",
        default=None,
        help="with --aistpp: comma-separated dancer ids left out for evaluation (default d02,d05,d11,d23; "
        "'' for none)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace songs already in --out")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    hours = args.hours if args.hours is not None else (0.0 if args.music else 1.0)
    try:
        summary = _generate(args, hours)
    except (FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"justlmd synth: error: {exc}", file=sys.stderr)
        return 2
    for sk in summary["skipped"]:
        print(f"justlmd synth: skipped {sk['file']}: {sk['reason']}", file=sys.stderr)
    n = len(summary["songs"])
    n_test = sum(s["split"] == "test" for s in summary["songs"])
    n_rec = sum(s.get("source") == "recording" for s in summary["songs"])
    hours = summary["seconds"] / 3600.0
    rate = summary["wall_seconds"] / 60.0 / max(hours, 1e-9)
    print(
        f"LMD-Synth: {n} songs ({n - n_test} train/val, {n_test} test; {n_rec} on real recordings, "
        f"{len(summary['skipped'])} skipped), {hours:.3f} h of audio in "
        f"{summary['wall_seconds']:.1f} s ({rate:.1f} min per hour of data) -> {args.out}"
    )
    return 0


def _generate(args: argparse.Namespace, hours: float) -> dict:
    from .generate import generate_dataset

    return generate_dataset(
        args.out,
        hours=hours,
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
        music_dir=args.music,
        max_recording_seconds=args.max_recording_seconds,
        aistpp_dir=args.aistpp,
        exclude_dancers=None
        if args.exclude_dancers is None
        else tuple(d.strip() for d in args.exclude_dancers.split(",") if d.strip()),
    )
