"""Benchmark: peak memory of a training run's data set-up (windows + normaliser fit), side by side.

What the trainer holds before its first step: :func:`justlmd.pipelines.training.load_windows` of
the training split (motion, music and lyric ids of every window, from the ``datasets`` cache the
builder made) and the motion and music normalisers fitted on them. Each variant runs in a fresh
process whose peak resident memory (``ru_maxrss``) is read at the end, so the figures include
Python, torch and the ``datasets`` cache mapping, and do not depend on what ran before.

Variants: ``this tree`` and each ``--at REV`` (that commit of this repository, exported with
``git archive`` into a temporary folder and put first on ``PYTHONPATH``), run round-robin
``--rounds`` times; the table shows the median peak, the window arrays' own size and the ratio of
the two, and each ``--at`` variant over ``this tree``. Build the data set's cache once first (any
training run on the folder does), or the first variant's figure includes the build.

    python benchmarks/bench_train_memory.py --data data/lmd-synth3 --at 0dc54e2
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from _machine import MachineProbe  # noqa: E402  (benchmarks/ is on sys.path: the script's folder)

CHILD = r"""
import json, resource, sys, time
import numpy as np
from justlmd.lmd_dataset.normalizer import MotionNormalizer
from justlmd.pipelines import training
from justlmd.pipelines.training import DataConfig, load_windows

a = json.loads(sys.argv[1])
dc = DataConfig(data_dir=a["data"], config="clips", clip_frames=a["clip_frames"], stride_frames=a["stride_frames"],
                validation_fraction=0.1, music_recipe=a["music_recipe"])
t0 = time.perf_counter()
w = load_windows(dc, {}, "train", False)
if hasattr(training, "fit_normalizers"):  # the trainer's own set-up
    norm, music = training.fit_normalizers(w)
else:  # a commit from before it: what its Trainer.setup did inline
    norm = MotionNormalizer(w.motion.shape[-1]).fit(w.motion)
    music = MotionNormalizer(w.music.shape[-1]).fit(w.music[w.has_music])
print(json.dumps({
    "module": training.__file__,
    "windows": int(len(w.motion)),
    "array_bytes": int(w.motion.nbytes + w.music.nbytes + w.text_ids.nbytes),
    "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    "seconds": time.perf_counter() - t0,
    "motion_range_sum": float((norm.data_max - norm.data_min).sum()),
    "music_range_sum": float((music.data_max - music.data_min).sum()),
}))
"""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    p.add_argument("--data", type=Path, required=True, help="an LMD-Synth or JustLMD folder")
    p.add_argument("--at", action="append", default=[], metavar="REV", help="also run this commit's code")
    p.add_argument("--clip-frames", type=int, default=150)
    p.add_argument("--stride-frames", type=int, default=15)
    p.add_argument("--music-recipe", default="beat41")
    p.add_argument("--rounds", type=int, default=1, help="round-robin rounds over the variants (median)")
    p.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    return p.parse_args(argv)


def export_rev(rev: str, dest: Path) -> Path:
    """``rev`` of this repository as a folder importable as ``justlmd`` (``dest/justlmd/...``)."""
    tree = dest / rev
    tree.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(REPO), "archive", rev], capture_output=True, check=False)
    if archive.returncode:
        raise SystemExit(f"--at {rev}: git archive failed: {archive.stderr.decode(errors='replace').strip()}")
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
    return tree


def run_variant(path: Path | None, args: argparse.Namespace) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    if path is not None:
        env["PYTHONPATH"] = str(path) + os.pathsep + env.get("PYTHONPATH", "")
    spec = {"data": str(args.data.resolve()), "clip_frames": args.clip_frames,
            "stride_frames": args.stride_frames, "music_recipe": args.music_recipe}  # fmt: skip
    # Run from the data folder's parent, not this repository: with PYTHONPATH set, the exported
    # tree's ``justlmd`` must be the one found, not the checkout's in the working directory.
    proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(spec)], capture_output=True, text=True,
                          env=env, cwd=str(args.data.resolve().parent), check=False)  # fmt: skip
    if proc.returncode:
        raise SystemExit(
            f"variant {path or 'this tree'} failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}"
        )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    probe = MachineProbe()
    runs: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        variants: dict[str, Path | None] = {"this tree": None}
        for rev in args.at:
            variants[f"at {rev}"] = export_rev(rev, Path(tmp))
        for _ in range(args.rounds):
            for name, path in variants.items():
                r = run_variant(path, args)
                runs.setdefault(name, []).append(r)
                print(f"[bench_train_memory] {name}: {r['peak_rss_bytes'] / 2**30:.2f} GiB peak "
                      f"({r['module']})", file=sys.stderr)  # fmt: skip
    base = statistics.median(r["peak_rss_bytes"] for r in runs["this tree"])
    rows = []
    print(f"\n{args.data}: {runs['this tree'][0]['windows']} training windows "
          f"of {args.clip_frames} frames\n")  # fmt: skip
    print("| code | peak RSS GiB | window arrays GiB | peak / arrays | vs this tree | s |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, rs in runs.items():
        peak = statistics.median(r["peak_rss_bytes"] for r in rs)
        arrays = rs[0]["array_bytes"]
        ref = runs["this tree"][0]
        same = all(r[k] == ref[k] for r in rs for k in ("motion_range_sum", "music_range_sum"))
        rows.append({"code": name, "peak_rss_bytes": peak, "array_bytes": arrays, "same_normaliser": same,
                     "seconds": statistics.median(r["seconds"] for r in rs), "runs": rs})  # fmt: skip
        print(f"| {name} | {peak / 2**30:.2f} | {arrays / 2**30:.2f} | {peak / arrays:.2f} | "
              f"{peak / base:.2f}× | {rows[-1]['seconds']:.0f} |")  # fmt: skip
    if not all(r["same_normaliser"] for r in rows):
        print("\nWARNING: the variants fitted different normalisers", file=sys.stderr)
    if args.out:
        res = {"benchmark": "train_memory", "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
               "machine": probe.info(), "data": str(args.data), "rows": rows}  # fmt: skip
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
