"""Benchmark: what beat snapping (``justlmd.lmd_dataset.core.beat_snap``) costs and gains.

Five MIDI songs at 80-160 BPM with exact beats (rendered in a temporary folder, as in
``bench_human.py``) are danced music-only by a bundled pipeline; each raw dance is then post-processed
as ``LMDPipeline`` does, with and without beat snapping, and timed (median of ``--repeats`` calls,
torch on ``--threads`` threads) beside the foot lock, which every call runs anyway. Beat lock (PLV
to the song's exact grid, Bailando's and FACT's detectors) before and after, and how many of the
dance's kinematic beats became anchors.

    python benchmarks/bench_beat_snap.py                       # 30 s songs, the real-dancer student
    python benchmarks/bench_beat_snap.py --model pipelines/pretrained/lmd-synth3-tiny --seconds 60
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_human import midi_sweep  # noqa: E402

DEFAULT = REPO / "pipelines" / "pretrained" / "lmd-synth3-tiny-fast"


def _median_seconds(repeats: int, fn, *args) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=DEFAULT, help=f"pipeline folder (default {DEFAULT})")
    ap.add_argument("--seconds", type=float, default=30.0, help="dance length per song (default 30)")
    ap.add_argument("--repeats", type=int, default=5, help="timed calls per song (median; default 5)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    import torch

    from justlmd.lmd_dataset.core.beat_snap import snap_features_to_beats
    from justlmd.lmd_dataset.core.foot_lock import lock_features
    from justlmd.lmd_dataset.core.metrics import beat_lock_or_nan, motion_beat_frames
    from justlmd.lmd_dataset.core.motion import features_to_joints
    from justlmd.lmd_dataset.core.music import load_audio
    from justlmd.pipelines import LMDPipeline

    torch.set_num_threads(args.threads)
    pipe = LMDPipeline.from_pretrained(str(args.model))
    pipe.set_progress_bar_config(disable=True)
    pipe.num_threads = args.threads
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, song in enumerate(midi_sweep(Path(tmp), args.seconds, args.seed)):
            y, sr = load_audio(song["audio"])
            out = pipe(y, None, sampling_rate=sr, start=song["start"], duration=args.seconds,
                       output_type="features", generator=torch.Generator().manual_seed(args.seed + i))  # fmt: skip
            raw = torch.as_tensor(out.features)
            tracked = (np.asarray(out.beats) - song["start"]) * 30.0
            exact = (song["beats"] - song["start"]) * 30.0
            snapped, anchors = snap_features_to_beats(raw, tracked)
            row = {"song": song["id"], "frames": int(raw.shape[1]), "anchors": len(anchors[0])}
            row["kinematic_beats"] = int(len(motion_beat_frames(features_to_joints(raw[0].double()).numpy())))
            for name, feats in (("off", raw), ("on", snapped)):
                j = features_to_joints(lock_features(feats)[0].double()).numpy()
                row[f"lock_{name}"] = beat_lock_or_nan(j, exact)
                row[f"lock_fact_{name}"] = beat_lock_or_nan(j, exact, beat_detector="fact")
            row["snap_ms"] = 1000 * _median_seconds(args.repeats, snap_features_to_beats, raw, tracked)
            row["foot_lock_ms"] = 1000 * _median_seconds(args.repeats, lock_features, raw)
            rows.append(row)
    print(f"\nBeat snapping, {args.model.name}, {args.seconds:g} s dances, {args.threads} thread(s)")
    print(
        "| song | kinematic beats | anchors | beat lock off -> on | FACT detector off -> on | snap ms | foot lock ms |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['song']} | {r['kinematic_beats']} | {r['anchors']} | {r['lock_off']:.2f} -> {r['lock_on']:.2f} | "
              f"{r['lock_fact_off']:.2f} -> {r['lock_fact_on']:.2f} | {r['snap_ms']:.1f} | {r['foot_lock_ms']:.1f} |")  # fmt: skip
    mean = {
        k: float(np.nanmean([r[k] for r in rows])) for k in ("lock_off", "lock_on", "snap_ms", "foot_lock_ms")
    }
    print(f"| mean | | | {mean['lock_off']:.2f} -> {mean['lock_on']:.2f} | | {mean['snap_ms']:.1f} | "
          f"{mean['foot_lock_ms']:.1f} |")  # fmt: skip
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"settings": {k: str(v) for k, v in vars(args).items()}, "rows": rows,
                                        "mean": mean}, indent=1) + "\n", encoding="utf-8")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
