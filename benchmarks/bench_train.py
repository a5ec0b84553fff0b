"""Benchmark: training samples per second on CPU, one process against two (torchrun / DDP).

A small LMD-Synth set (synthetic; seed 90213, not the bundled model's training seed) is made in
a temporary folder and its ``clips`` windows are built once into a shared ``datasets`` cache, so
the timed runs only read it. Then the same short run (``--steps`` optimiser steps of the bundled
training config: same model, same global batch) is launched as separate commands:

* ``1 proc x 1 thread``: ``OMP_NUM_THREADS=1 python -m justlmd.pipelines.train_cli ...``
* ``1 proc x 2 threads``: the same with ``OMP_NUM_THREADS=2`` (one process using both cores);
* ``2 procs x 1 thread``: ``ACCELERATE_USE_CPU=true OMP_NUM_THREADS=1 torchrun --nproc_per_node 2
  -m justlmd.pipelines.train_cli ...`` (gloo DDP; each rank takes half of the global batch).

Throughput = global batch x steps / seconds, from the trainer's ``log.csv`` (``wall_seconds`` per
step), skipping the first ``--skip`` steps (allocator and oneDNN warm-up); setup (data, MiniLM,
model) is reported apart. The three variants are run round-robin ``--rounds`` times and the
medians compared, so machine-load drift hits them alike. Ratios: two processes over one process
with one thread (scaling with the cores), and over one process with two threads (the better way
to use the same two cores).

    python benchmarks/bench_train.py
    python benchmarks/bench_train.py --quick        # 6 steps, batch 8, tiny data: a smoke test
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from _machine import MachineProbe  # noqa: E402  (benchmarks/ is on sys.path: the script's folder)
from _served_demo import free_port  # noqa: E402

CONFIG = REPO / "pipelines" / "configs" / "lmd_synth_tiny.yaml"
VARIANTS = {
    "1 proc x 1 thread": {"procs": 1, "threads": 1},
    "1 proc x 2 threads": {"procs": 1, "threads": 2},
    "2 procs x 1 thread": {"procs": 2, "threads": 1},
}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    p.add_argument("--config", type=Path, default=CONFIG, help=f"training config (default {CONFIG})")
    p.add_argument("--steps", type=int, default=30, help="optimiser steps per run (default 30)")
    p.add_argument("--skip", type=int, default=5, help="first steps left out of the throughput (default 5)")
    p.add_argument("--batch-size", type=int, default=None, help="global batch (default: the config's)")
    p.add_argument("--hours", type=float, default=0.1, help="hours of LMD-Synth to train on (default 0.1)")
    p.add_argument("--seed", type=int, default=90213, help="synth seed (default 90213)")
    p.add_argument("--rounds", type=int, default=2, help="round-robin rounds over the variants (median)")
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma list of the variants to run")
    p.add_argument("--model-overrides", default=None, help="JSON model.overrides (default: the config's)")
    p.add_argument(
        "--quick", action="store_true", help="tiny data, batch 8, 6 steps, one round, a small model"
    )
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "train.json")
    args = p.parse_args(argv)
    if args.quick:
        args.steps, args.skip, args.rounds = 6, 2, 1
        args.batch_size = args.batch_size or 8
        args.model_overrides = args.model_overrides or json.dumps(
            {
                "d_model": 32,
                "num_layers": 2,
                "num_heads": 2,
                "ff_dim": 64,
                "num_cond_layers": 1,
                "dropout": 0.0,
            }
        )
    if args.skip >= args.steps - 1:
        p.error("--skip must leave at least two timed steps")
    return args


def make_data(root: Path, hours: float, seed: int, tiny: bool) -> dict:
    from justlmd.lmd_dataset.synth.generate import generate_dataset

    summary = generate_dataset(root, hours=hours, seed=seed, workers=1, tiny=tiny, progress=False)
    return {"songs": len(summary["songs"]), "audio_seconds": summary["seconds"]}


def overrides(args, data: Path, cache: Path, out: Path, batch: int) -> list[str]:
    items = [
        f"output_dir={out}",
        f"data.data_dir={data}",
        f"data.cache_dir={cache}",
        f"batch_size={batch}",
        f"max_steps={args.steps}",
        "log_every=1",
        "val_every=0",
        "val_batches=1",
        "checkpoint_every=0",
        "sample_every=0",
        "sample_windows=2",
        "sample_steps=2",
        "time_limit_minutes=null",
    ]
    if args.model_overrides:
        items.append(f"model.overrides={args.model_overrides}")
    return items


def run_variant(name: str, args, data: Path, cache: Path, work: Path, batch: int, tag: str) -> dict:
    v = VARIANTS[name]
    out = work / f"run-{tag}"
    env = {
        **os.environ,
        "OMP_NUM_THREADS": str(v["threads"]),
        "MKL_NUM_THREADS": str(v["threads"]),
        "HF_HUB_OFFLINE": "1",
        "HF_DATASETS_OFFLINE": "1",
        "PYTHONPATH": str(REPO),
    }
    train = [
        "-m",
        "justlmd.pipelines.train_cli",
        "--config",
        str(args.config),
        "--no-progress",
        "--no-export",
    ]
    if v["procs"] == 1:
        cmd = [sys.executable, *train]
    else:
        env["ACCELERATE_USE_CPU"] = "true"
        cmd = [
            sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", str(v["procs"]),
            "--master_addr", "127.0.0.1", "--master_port", str(free_port()), *train,
        ]  # fmt: skip
    cmd += overrides(args, data, cache, out, batch)
    t = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=REPO, timeout=3600)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"{name} failed ({' '.join(cmd)}):\n{proc.stderr[-3000:]}")
    with open(out / "log.csv") as fh:
        rows = [r for r in csv.DictReader(fh)]
    walls = {int(r["step"]): float(r["wall_seconds"]) for r in rows if r.get("wall_seconds")}
    if args.steps not in walls or args.skip not in walls:
        raise RuntimeError(f"{name}: log.csv lacks steps {args.skip} and {args.steps}")
    timed = walls[args.steps] - walls[args.skip]
    n = args.steps - args.skip
    return {
        "command_wall_s": wall,
        "train_seconds": walls[args.steps],
        "setup_and_teardown_s": wall - walls[args.steps],
        "timed_steps": n,
        "timed_s": timed,
        "s_per_step": timed / n,
        "samples_per_s": batch * n / timed,
    }


def markdown_table(result: dict) -> str:
    out = [
        "| variant | samples/s | s/step | setup s | vs 1 proc x 1 thread |",
        "|---|---:|---:|---:|---:|",
    ]
    base = result["variants"].get("1 proc x 1 thread", {}).get("samples_per_s")
    for name, r in result["variants"].items():
        rel = f"{r['samples_per_s'] / base:.2f}x" if base else "-"
        out.append(
            f"| {name} | {r['samples_per_s']:.1f} | {r['s_per_step']:.3f} | {r['setup_and_teardown_s']:.1f} | {rel} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    names = [n.strip() for n in args.variants.split(",") if n.strip()]
    for n in names:
        if n not in VARIANTS:
            raise SystemExit(f"unknown variant {n!r}; choose from {list(VARIANTS)}")
    probe = MachineProbe()  # load average and CPU ticks at the start
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from justlmd.pipelines.training import DataConfig, load_config

    cfg = load_config(
        args.config, [f"model.overrides={args.model_overrides}"] if args.model_overrides else []
    )
    batch = args.batch_size or cfg.batch_size
    if batch % 2:
        raise SystemExit(f"the global batch must be even to split over two processes, got {batch}")
    with tempfile.TemporaryDirectory(prefix="justlmd-bench-train-") as tmp:
        work = Path(tmp)
        data, cache = work / "lmd-synth", work / "datasets-cache"
        t = time.perf_counter()
        facts = make_data(data, args.hours, args.seed, tiny=args.quick)
        synth_s = time.perf_counter() - t
        # Build the windows once (the runs then reuse the datasets cache, as a second run would).
        from justlmd.lmd_dataset.hub.builder import build_dataset

        dc: DataConfig = cfg.data
        t = time.perf_counter()
        ds = build_dataset(
            data,
            config_name=dc.config,
            cache_dir=str(cache),
            clip_frames=dc.clip_frames,
            stride_frames=dc.stride_frames,
            validation_fraction=dc.validation_fraction,
            clip_audio=False,
        )
        build_s = time.perf_counter() - t
        windows = {k: len(v) for k, v in ds.items()}
        del ds
        runs: dict[str, list[dict]] = {n: [] for n in names}
        for r in range(args.rounds):
            for n in names:
                res = run_variant(n, args, data, cache, work, batch, f"{r}-{n.replace(' ', '')}")
                runs[n].append(res)
                print(f"  round {r + 1} {n}: {res['samples_per_s']:.1f} samples/s", flush=True)

    variants = {}
    for n, rs in runs.items():
        variants[n] = {
            "procs": VARIANTS[n]["procs"],
            "threads_per_proc": VARIANTS[n]["threads"],
            "samples_per_s": statistics.median(x["samples_per_s"] for x in rs),
            "s_per_step": statistics.median(x["s_per_step"] for x in rs),
            "setup_and_teardown_s": statistics.median(x["setup_and_teardown_s"] for x in rs),
            "runs": rs,
        }

    def ratio(a: str, b: str) -> float | None:
        if a in variants and b in variants:
            return variants[a]["samples_per_s"] / variants[b]["samples_per_s"]
        return None

    result = {
        "benchmark": "train",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "quick": args.quick,
        "machine": probe.info(),
        "settings": {
            "config": str(args.config),
            "model": {"preset": cfg.model.preset, "overrides": cfg.model.overrides},
            "global_batch": batch,
            "steps": args.steps,
            "skipped_steps": args.skip,
            "rounds": args.rounds,
            "mixed_precision": cfg.mixed_precision,
        },
        "data": {
            **facts,
            "synth_seed": args.seed,
            "windows": windows,
            "synth_s": synth_s,
            "build_s": build_s,
            "note": "LMD-Synth (synthetic)",
        },
        "variants": variants,
        "ratios": {
            "2 procs / 1 proc x 1 thread": ratio("2 procs x 1 thread", "1 proc x 1 thread"),
            "2 procs / 1 proc x 2 threads": ratio("2 procs x 1 thread", "1 proc x 2 threads"),
            "1 proc x 2 threads / 1 proc x 1 thread": ratio("1 proc x 2 threads", "1 proc x 1 thread"),
        },
    }
    from justlmd.lmd_dataset.core.io_utils import atomic_path

    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as f:
        f.write_text(json.dumps(result, indent=2) + "\n")
    print(
        f"\nTraining throughput: global batch {batch}, {args.steps} steps (first {args.skip} skipped), "
        f"median of {args.rounds} round(s); {sum(windows.values())} windows\n"
    )
    print(markdown_table(result))
    for k, v in result["ratios"].items():
        if v is not None:
            print(f"{k}: {v:.2f}")
    print(f"{probe.summary()}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
