"""Benchmark: the foot-contact clean-up (``justlmd.lmd_dataset.core.foot_lock``) on the bundled model.

A few LMD-Synth songs (synthetic; seeds that are not the training set's, rendered in a temporary
folder) are danced by the bundled pipeline with their timed lyrics, over the span the synth's own
dance covers. Each generated dance is scored raw (``output_type="features"``: no beat snap, no
lock, no pop guard) and after the lock (the pipeline's default settings, applied to the same raw
features with :func:`justlmd.lmd_dataset.core.foot_lock.lock_features`, the call ``LMDPipeline``
makes; the pipeline beat-snaps before it and guards against pops after it), beside
the synth's ground-truth dance raw and locked with its own velocity contacts:

* foot sliding (``justlmd.lmd_dataset.core.metrics.foot_sliding``): cm per planted frame (lower is better);
* PFC (EDGE, ``justlmd.lmd_dataset.core.metrics.physical_foot_contact``), mean over 5 s segments as
  ``justlmd evaluate`` scores it (lower is better);
* pop: the largest increase, over joints, of a joint's largest frame-to-frame displacement (cm;
  0 = the lock made no joint faster than it ever was), and the increase of the dance's largest
  frame-to-frame joint displacement (any joint: the fastest moment of the dance);
* the share of frames the lock changed, and its runtime per song and per 30 s of dance (median
  of ``--repeats`` calls, torch on ``--threads`` threads);
* where the sliding that is left comes from (:func:`sliding_sources`): the planted (foot joint,
  frame) pairs of the locked dance split into those the lock holds, those in its fades, and those
  it leaves alone, each with its share of the pairs, its mean sliding and its share of the total,
  and of the fading and untouched ones the share that lie in runs of at most 2 slow frames of the
  raw dance (a foot that creeps in steps, as the 3-frame patches of the bundled models make it).

    python benchmarks/bench_foot_lock.py                 # 3 songs of 30 s, DDIM 50 steps
    python benchmarks/bench_foot_lock.py --quick         # 3 songs of 12 s, 10 steps
"""

from __future__ import annotations

import argparse
import json
import platform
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

BUNDLED = REPO / "pipelines" / "pretrained" / "lmd-synth-tiny"
SEGMENT = 150  # frames: the 5 s segments of justlmd evaluate


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    p.add_argument("--model", type=Path, default=BUNDLED, help=f"pipeline folder (default {BUNDLED})")
    p.add_argument("--songs", type=int, default=3, help="number of LMD-Synth songs (default 3)")
    p.add_argument("--seconds", type=float, default=30.0, help="song length, seconds (default 30)")
    p.add_argument("--seed", type=int, default=90300, help="synth seed of the first song (+1 per song)")
    p.add_argument("--steps", type=int, default=50, help="DDIM steps (default 50)")
    p.add_argument("--repeats", type=int, default=5, help="timed lock calls per song (median)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--quick", action="store_true", help="12 s songs, 10 steps, 3 timed calls")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "foot_lock.json")
    args = p.parse_args(argv)
    if args.quick:
        args.seconds, args.steps, args.repeats = 12.0, 10, 3
    return args


def segment_pfc(joints: np.ndarray) -> float:
    """PFC averaged over the 5 s segments of a dance (a shorter dance: the whole clip)."""
    from justlmd.lmd_dataset.core.metrics import physical_foot_contact

    n = joints.shape[0]
    starts = range(0, n - SEGMENT + 1, SEGMENT) if n >= SEGMENT else [0]
    return float(np.mean([physical_foot_contact(joints[s : s + min(SEGMENT, n)]) for s in starts]))


def max_step(joints: np.ndarray) -> np.ndarray:
    """(24,) each joint's largest frame-to-frame displacement, metres."""
    return np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=0)


def score(raw_joints: np.ndarray, joints: np.ndarray) -> dict:
    from justlmd.lmd_dataset.core.metrics import foot_sliding

    return {
        "foot_sliding_cm": foot_sliding(joints),
        "pfc": segment_pfc(joints),
        "pop_cm": float(max(0.0, (max_step(joints) - max_step(raw_joints)).max()) * 100.0),
        "pop_fastest_cm": float(max(0.0, max_step(joints).max() - max_step(raw_joints).max()) * 100.0),
    }


SOURCES = ("held", "fading", "untouched")


def _slow_run_lengths(slow: np.ndarray) -> np.ndarray:
    """(T, C) bool -> (T, C) the length of the run of True each True frame is in (0 elsewhere)."""
    from justlmd.lmd_dataset.core.foot_lock import contact_segments

    out = np.zeros(slow.shape, dtype=np.int64)
    for c in range(slow.shape[1]):
        for s, e in contact_segments(slow[:, c]):
            out[s:e, c] = e - s
    return out


def _summarise(sums: dict) -> dict:
    """Per source ``(pairs, summed cm, pairs in short raw runs)`` -> the shares and means of
    :func:`sliding_sources`."""
    total = sum(n for n, _, _ in sums.values())
    total_cm = sum(cm for _, cm, _ in sums.values())
    return {
        name: {
            "pairs": n,
            "share": n / max(total, 1),
            "cm": cm / n if n else 0.0,
            "share_of_sliding": cm / total_cm if total_cm > 0 else 0.0,
            "short_raw_runs": short / n if n else 0.0,
        }
        for name, (n, cm, short) in sums.items()
    }


def sliding_sources(raw_joints: np.ndarray, joints: np.ndarray, weight: np.ndarray) -> dict:
    """Where a locked dance's foot sliding comes from.

    Args:
        raw_joints, joints: (T, 24, 3) the dance before and after the lock (metres, 30 fps).
        weight: (T, 2) the lock's per-foot weight (``FootLockInfo.weight``: 1 held, (0, 1) in a
            fade, 0 untouched).

    Returns:
        Per source (``held``, ``fading``, ``untouched``): ``pairs`` (how many planted (joint,
        frame) pairs of :func:`justlmd.lmd_dataset.core.metrics.foot_sliding`), ``share`` of all
        of them, their mean sliding ``cm``, ``share_of_sliding``, and ``short_raw_runs``: the
        share of them that are slow in the raw dance too, in a run of at most 2 slow frames.
    """
    from justlmd.lmd_dataset.core.metrics import foot_slide_pairs

    slide, planted = foot_slide_pairs(joints)  # (T-1, 4): l_ankle, r_ankle, l_toe, r_toe
    _, raw_slow = foot_slide_pairs(raw_joints)
    runs = _slow_run_lengths(raw_slow)
    short = (runs >= 1) & (runs <= 2)
    w = weight[:-1][:, [0, 1, 0, 1]]  # each foot joint's foot
    masks = {"held": w >= 1.0, "fading": (w > 0.0) & (w < 1.0), "untouched": w <= 0.0}
    sums = {}
    for name in SOURCES:
        m = masks[name] & planted
        sums[name] = (int(m.sum()), float(slide[m].sum()), int((m & short).sum()))
    return _summarise(sums)


def pool_sources(per_song: list[dict]) -> dict:
    """:func:`sliding_sources` of several dances pooled over their planted pairs."""
    return _summarise(
        {
            name: (
                sum(s[name]["pairs"] for s in per_song),
                sum(s[name]["pairs"] * s[name]["cm"] for s in per_song),
                sum(s[name]["pairs"] * s[name]["short_raw_runs"] for s in per_song),
            )
            for name in SOURCES
        }
    )


def sources_table(sources: dict) -> str:
    out = [
        "| planted foot frames of the locked dance | share | sliding cm | share of the sliding "
        "| in raw slow runs of <= 2 frames |",
        "|---|---:|---:|---:|---:|",
    ]
    for name in SOURCES:
        r = sources[name]
        out.append(
            f"| {name} | {100 * r['share']:.1f} % | {r['cm']:.3f} | {100 * r['share_of_sliding']:.0f} % "
            f"| {100 * r['short_raw_runs']:.0f} % |"
        )
    return "\n".join(out)


def timed_lock(features: np.ndarray, repeats: int, **options) -> tuple[np.ndarray, object, float]:
    from justlmd.lmd_dataset.core.foot_lock import lock_features

    locked, info = lock_features(features, return_info=True, **options)  # warm-up (and the result)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        lock_features(features, **options)
        times.append(time.perf_counter() - t)
    return locked, info, statistics.median(times)


def markdown_table(result: dict) -> str:
    out = [
        "| dance | foot sliding (cm / planted frame) | PFC | pop: any joint / fastest (cm), mean (max) | frames changed "
        "| lock ms (per 30 s) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for row in result["rows"]:
        ms = "-" if row.get("lock_ms") is None else f"{row['lock_ms']:.1f} ({row['lock_ms_per_30s']:.1f})"
        changed = "-" if row.get("changed") is None else f"{100 * row['changed']:.0f} %"
        pop = (
            "-"
            if row.get("pop_cm") is None
            else f"{row['pop_cm']:.2f} / {row['pop_fastest_cm']:.2f} ({row['pop_cm_max']:.2f} / {row['pop_fastest_cm_max']:.2f})"
        )
        out.append(
            f"| {row['label']} | {row['foot_sliding_cm']:.3f} | {row['pfc']:.3f} | {pop} | {changed} | {ms} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    from justlmd.lmd_dataset.core.motion import features_to_joints
    from justlmd.lmd_dataset.synth import music
    from justlmd.lmd_dataset.synth.generate import synthesize
    from justlmd.pipelines.pipeline_lmd import load_pipeline

    if not (args.model / "model_index.json").is_file():
        print(f"bench_foot_lock: no pipeline at {args.model}", file=sys.stderr)
        return 2
    pipe = load_pipeline(args.model)
    pipe.set_progress_bar_config(disable=True)
    per_song = []
    with tempfile.TemporaryDirectory(prefix="justlmd-bench-footlock-") as tmp:
        for k in range(args.songs):
            seed = args.seed + k
            song = synthesize(seed, args.seconds)
            wav = music.render_song(song.plan, Path(tmp) / f"song{k}.wav")
            lines = [(ln.text, ln.start, ln.end) for ln in song.lines]
            frames = song.motion.num_frames
            t = time.perf_counter()
            raw = pipe(
                str(wav),
                lines,
                start=float(song.dance.t0),
                duration=frames / 30.0,
                num_inference_steps=args.steps,
                generator=torch.Generator().manual_seed(seed),
                output_type="features",
            ).features[0]
            gen_s = time.perf_counter() - t
            locked, info, lock_s = timed_lock(raw, args.repeats)
            own, own_info, own_s = timed_lock(raw, args.repeats, kinematic_contacts=False)
            one, one_info, one_s = timed_lock(raw, args.repeats, max_drift=None)
            j_raw = features_to_joints(raw.astype(np.float64))
            j_lock = features_to_joints(locked.astype(np.float64))
            j_own = features_to_joints(own.astype(np.float64))
            j_one = features_to_joints(one.astype(np.float64))
            gt = song.motion.features()
            gt_locked, gt_info, _ = timed_lock(gt, 1)
            j_gt = features_to_joints(gt.astype(np.float64))
            j_gt_lock = features_to_joints(gt_locked.astype(np.float64))
            n = raw.shape[0]
            per_song.append(
                {
                    "seed": seed,
                    "frames": n,
                    "generate_s": gen_s,
                    "model": score(j_raw, j_raw),
                    "model_locked": {
                        **score(j_raw, j_lock),
                        "changed": float(info.changed.any(axis=1).mean()),
                        "lock_s": lock_s,
                    },
                    "model_locked_own": {
                        **score(j_raw, j_own),
                        "changed": float(own_info.changed.any(axis=1).mean()),
                        "lock_s": own_s,
                    },
                    "model_locked_one_anchor": {
                        **score(j_raw, j_one),
                        "changed": float(one_info.changed.any(axis=1).mean()),
                        "lock_s": one_s,
                    },
                    "ground_truth": score(j_gt, j_gt),
                    "ground_truth_locked": {
                        **score(j_gt, j_gt_lock),
                        "changed": float(gt_info.changed.any(axis=1).mean()),
                    },
                    "model_contact_share": float(info.contact.mean()),
                    "sliding_sources": sliding_sources(j_raw, j_lock, info.weight),
                }
            )
            print(
                f"song {k} (seed {seed}, {n} frames): generated in {gen_s:.1f} s, lock {1000 * lock_s:.1f} ms",
                file=sys.stderr,
            )

    def mean(key: str, field: str):
        vals = [s[key].get(field) for s in per_song]
        return None if any(v is None for v in vals) else float(np.mean(vals))

    frames = sum(s["frames"] for s in per_song)
    rows = []
    for key, label in (
        ("model", "model, raw (`foot_lock=False`)"),
        ("model_locked", "model, locked (default: its contacts and the kinematic ones)"),
        ("model_locked_own", "model, locked on its own contacts only (`kinematic_contacts=False`)"),
        (
            "model_locked_one_anchor",
            "model, locked, one anchor per contact however far it drifts (`max_drift=None`)",
        ),
        ("ground_truth", "ground truth (LMD-Synth)"),
        ("ground_truth_locked", "ground truth, locked (own velocity contacts, default lock)"),
    ):
        row = {
            "label": label,
            "foot_sliding_cm": mean(key, "foot_sliding_cm"),
            "pfc": mean(key, "pfc"),
            "pop_cm": mean(key, "pop_cm") if "locked" in key else None,
            "pop_fastest_cm": mean(key, "pop_fastest_cm") if "locked" in key else None,
            "changed": mean(key, "changed"),
            "lock_ms": None,
        }
        if key.startswith("model_locked"):
            ms = 1000 * float(np.mean([s[key]["lock_s"] for s in per_song]))
            row.update(lock_ms=ms, lock_ms_per_30s=ms * 900.0 / (frames / len(per_song)))
        if "locked" in key:
            row["pop_cm_max"] = float(max(s[key]["pop_cm"] for s in per_song))
            row["pop_fastest_cm_max"] = float(max(s[key]["pop_fastest_cm"] for s in per_song))
        rows.append(row)
    result = {
        "benchmark": "foot_lock",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "torch_threads": args.threads,
        "model": str(args.model),
        "songs": args.songs,
        "song_seconds": args.seconds,
        "seed": args.seed,
        "steps": args.steps,
        "rows": rows,
        "sliding_sources": pool_sources([s["sliding_sources"] for s in per_song]),
        "per_song": per_song,
        "command": "python benchmarks/bench_foot_lock.py"
        + ("" if args.model == BUNDLED else f" --model {args.model}")
        + (" --quick" if args.quick else ""),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(markdown_table(result))
    print("\nWhere the locked dance's sliding is left (default lock):\n")
    print(sources_table(result["sliding_sources"]))
    print(
        f"\n{args.songs} LMD-Synth songs (seeds {args.seed}..{args.seed + args.songs - 1}, "
        f"~{args.seconds:g} s), DDIM {args.steps} steps, {frames} frames in all; "
        f"lock timed on {args.threads} torch thread(s). Results: {args.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
