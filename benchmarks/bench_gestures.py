"""Lyric-gesture accuracy per keyword on an LMD-Synth folder's validation (or test) songs.

The tuning set for anything about the words: ``bench_human.py`` scores the test songs, which
are kept for the final figures; this scores the songs the training run held out for validation
(``data.validation_fraction`` 0.1, the builder's hash rule), so recipes can be compared and chosen
without touching the test split. Dances with lyrics, 60 s from the start of each song's dance,
DDIM (the model's steps), seed 0 + song index, beat snapping off unless asked for.

    python benchmarks/bench_gestures.py --data data/lmd-synth3 \\
        --model "bundled=pipelines/pretrained/lmd-synth3-tiny" --model "new=runs/x/pipeline,gl=2" \\
        --out benchmarks/results/gestures_validation.json

Prints a table: pooled accuracy (lines with the called-for gesture and no other / lines) and
per keyword, for the ground truth and each model.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def load_songs(data_dir: Path, split: str, seconds: float, validation_fraction: float) -> list[dict]:
    """``split`` "validation": the training folder's held-out songs; "test": ``Songs_Test``."""
    import bench_human

    from justlmd.lmd_dataset.hub.builder import is_validation_song

    if split == "validation":
        root = data_dir / "Songs_Synth"
        dirs = [d for d in sorted(root.iterdir()) if is_validation_song(d.name, validation_fraction)]
    else:
        dirs = sorted((data_dir / "Songs_Test").iterdir())
    songs = bench_human.load_songs(dirs, seconds)
    if not songs:
        raise SystemExit(f"{data_dir}: no {split} songs with synth.json, a motion fit and audio.wav")
    return songs


def score(joints_per_song: list[np.ndarray], songs: list[dict]) -> dict:
    from bench_human import gesture_per_keyword

    per = gesture_per_keyword([(j, None) for j in joints_per_song], songs)
    hits, lines = sum(h for h, _ in per.values()), sum(t for _, t in per.values())
    return {"accuracy": hits / lines if lines else float("nan"), "lines": lines, "per_keyword": per}


def main(argv: list[str] | None = None) -> int:
    from bench_human import dance_songs, parse_model_spec

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, type=Path, help="LMD-Synth folder (Songs_Synth/, Songs_Test/)")
    ap.add_argument("--model", action="append", required=True,
                    help="NAME=PATH[@STEPS][,g=G][,gl=GL][,snap=0|1] (repeatable)")  # fmt: skip
    ap.add_argument("--split", choices=("validation", "test"), default="validation")
    ap.add_argument("--validation-fraction", type=float, default=0.1, help="the training run's (default 0.1)")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="write the results as JSON")
    args = ap.parse_args(argv)

    import torch

    from justlmd.pipelines import LMDPipeline

    torch.set_num_threads(1)
    songs = load_songs(args.data, args.split, args.seconds, args.validation_fraction)
    res = {
        "settings": {**vars(args), "data": str(args.data), "out": str(args.out)},
        "songs": [s["id"] for s in songs],
    }
    rows = {"ground truth": score([s["joints"] for s in songs], songs)}
    for spec in args.model:
        name, path, steps, options = parse_model_spec(spec, None)
        options = {"beat_snap": False, **options}
        pipe = LMDPipeline.from_pretrained(path)
        pipe.set_progress_bar_config(disable=True)
        t = time.perf_counter()
        dances = dance_songs(pipe, songs, args.seconds, args.seed, steps, lyrics=True, **options)
        rows[name] = {**score([j for j, _ in dances], songs), "seconds": time.perf_counter() - t}
        print(f"[bench_gestures] {name}: {rows[name]['seconds']:.0f} s", file=sys.stderr)
    res["rows"] = rows
    kws = sorted({k for r in rows.values() for k in r["per_keyword"]})
    print(
        f"Gesture accuracy on {len(songs)} {args.split} songs of {args.data} ({rows['ground truth']['lines']} keyword lines)"
    )
    print("| system | pooled | " + " | ".join(kws) + " |\n|---|---:|" + "---:|" * len(kws))
    for name, r in rows.items():
        cells = [
            f"{r['per_keyword'][k][0]}/{r['per_keyword'][k][1]}" if k in r["per_keyword"] else "" for k in kws
        ]
        print(f"| {name} | {100 * r['accuracy']:.1f} % | " + " | ".join(cells) + " |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=1, default=str) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
