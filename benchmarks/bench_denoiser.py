"""Benchmark: one guided denoiser step, batched against separate passes, per size/batch/dtype.

A guided step with guidance 2 and lyrics guidance 1 needs three predictions per sample (full
conditions, music only, unconditional; ``justlmd.models.sampling``). Two ways to get them, timed side by
side in the same process, alternating which goes first:

* ``batched``: ONE forward pass over ``3 B`` rows (``justlmd.models.sampling.predict_x0_guided``, what
  the pipeline runs);
* ``separate``: THREE forward passes of ``B`` rows each (one per condition), then the same
  guidance formula.

Each with the condition cache (``LMDDenoiser.encode_condition`` once, cross-attention keys/values
included, reused by every step: the pipeline's path) and without (the conditions go through the
condition encoder at every call), in fp32 and bf16 (the model cast with ``.to(torch.bfloat16)``),
at batch 1 and 8, for the bundled size (the config of ``pipelines/pretrained/lmd-synth-tiny``, or
of the training config when that folder is absent) and the reference size (d = 512, 8 layers,
one token per frame), all at 150 frames (one 5 s window). Inputs are random: the step time does
not depend on the values.

Reported: median step time (ms) of each mode, the batched/separate ratio (medians measured in the
same loop), FLOPs per step (``torch.utils.flop_counter``) and the achieved GFLOP/s, and peak
memory: each configuration runs again in a fresh subprocess, which resets the kernel's peak-RSS
counter (``/proc/self/clear_refs``) after building the model, inputs and cache and reads
``VmHWM`` after two steps; "step MB" is that peak minus the resident size before the steps.

Target: at the reference size the batched guidance step takes <= 0.6x the time of the separate
passes.

    python benchmarks/bench_denoiser.py
    python benchmarks/bench_denoiser.py --quick     # small shapes, a few repeats: a smoke test
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from _machine import MachineProbe  # noqa: E402  (benchmarks/ is on sys.path: the script's folder)

BUNDLED = REPO / "pipelines" / "pretrained" / "lmd-synth-tiny"
BUNDLED_CONFIG = REPO / "pipelines" / "configs" / "lmd_synth_tiny.yaml"
GUIDANCE, LYRICS_GUIDANCE = 2.0, 1.0
TARGET_RATIO = 0.6
TIMESTEP = 500


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    p.add_argument(
        "--model", type=Path, default=BUNDLED, help="pipeline folder whose denoiser config is 'bundled'"
    )
    p.add_argument("--sizes", default="bundled,reference", help="comma list of bundled, reference")
    p.add_argument("--batches", default="1,8", help="batch sizes B (default 1,8)")
    p.add_argument("--dtypes", default="fp32,bf16", help="fp32, bf16 (default both)")
    p.add_argument("--frames", type=int, default=150, help="frames per window (default 150)")
    p.add_argument(
        "--seconds-per-mode",
        type=float,
        default=3.0,
        help="aim for about this much timed work per mode and config (repeats between --min/--max-repeats)",
    )
    p.add_argument("--min-repeats", type=int, default=10)
    p.add_argument("--max-repeats", type=int, default=30)
    p.add_argument("--no-memory", action="store_true", help="skip the peak-memory subprocesses")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    p.add_argument("--quick", action="store_true", help="60 frames, B=1, 2 repeats, memory of one config")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "denoiser.json")
    p.add_argument("--memory-worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.quick:
        args.frames = 60
        args.batches = "1"
        args.min_repeats = args.max_repeats = 2
        args.seconds_per_mode = 0.0
    return args


# ------------------------------------------------------------------------------------ model + inputs


def size_config(size: str, model_dir: Path) -> tuple[dict, str]:
    """Denoiser config of ``size`` ('bundled' / 'reference') and where it came from."""
    from justlmd.models.denoiser import PRESETS

    if size == "reference":
        return dict(PRESETS["reference"]), "PRESETS['reference']"
    if size != "bundled":
        raise SystemExit(f"unknown size {size!r}; expected bundled or reference")
    cfg_file = model_dir / "denoiser" / "config.json"
    if cfg_file.is_file():
        cfg = {k: v for k, v in json.loads(cfg_file.read_text()).items() if not k.startswith("_")}
        return cfg, str(cfg_file)
    import yaml

    m = yaml.safe_load(BUNDLED_CONFIG.read_text())["model"]
    return {**PRESETS[m["preset"]], **(m.get("overrides") or {})}, f"{BUNDLED_CONFIG} (no saved pipeline)"


def build(config: dict, batch: int, frames: int, dtype_name: str, seed: int = 0):
    """(model, x (B,T,151), conditions) in ``dtype``; random weights and inputs."""
    import torch
    from diffusers.utils import logging as diffusers_logging

    from justlmd.models.denoiser import LMDDenoiser
    from justlmd.models.sampling import Conditioning

    diffusers_logging.set_verbosity_error()  # the ".to(bfloat16) casts directly" notice, once per config
    torch.manual_seed(seed)
    model = LMDDenoiser(**config).eval()
    # The zero-initialised output/FiLM layers would make every prediction 0 and hide mismatches
    # in the batched/separate check: give them random weights too.
    with torch.no_grad():
        for name, prm in model.named_parameters():
            if ("film" in name or "output_proj" in name) and name.endswith("weight"):
                prm.normal_(0.0, 0.02)
    dtype = {"fp32": torch.float32, "bf16": torch.bfloat16}[dtype_name]
    model = model.to(dtype)
    c = model.config
    g = torch.Generator().manual_seed(seed + 1)
    x = torch.randn(batch, frames, c.motion_dim, generator=g).to(dtype)
    music = torch.randn(batch, frames, c.music_dim, generator=g).to(dtype)
    lyrics = torch.randn(batch, frames, c.lyrics_dim, generator=g).to(dtype)
    active = (torch.arange(frames) % 90 < 60)[None].expand(batch, frames).clone()  # lines with gaps
    lyrics = lyrics * active[..., None]
    return model, x, Conditioning(music=music, lyrics=lyrics, lyrics_active=active)


def make_steps(model, x, cond):
    """``{(mode, cache): step()}`` for mode batched/separate, cache True/False."""
    import torch

    from justlmd.models.sampling import predict_x0_guided, prepare_guidance

    t = torch.tensor(TIMESTEP)
    guided = prepare_guidance(model, cond, GUIDANCE, LYRICS_GUIDANCE)  # cached conditions + K/V
    if guided.num_blocks != 3:
        raise RuntimeError(f"expected 3 guidance rows, got {guided.num_blocks}")
    # The same rows without a cache: predict_x0_guided then passes the conditions at every call.
    uncached = dataclasses.replace(guided, cache=None, expanded=cond.repeat(guided.num_blocks))
    b = x.shape[0]
    flags = guided.flags  # [(drop_music, drop_lyrics)] in block order: full, music-only, uncond
    caches = [
        model.encode_condition(
            cond.music,
            cond.lyrics,
            cond.lyrics_active,
            None,
            torch.full((b,), dm),
            torch.full((b,), dl),
            precompute_kv=True,
        )
        for dm, dl in flags
    ]

    rows = dict(guided.rows)  # not ``guided`` itself: the separate steps must not keep its cache alive

    def combine(preds: list) -> torch.Tensor:
        x_ = {name: preds[j].float() for name, j in rows.items()}
        out = x_["uncond"] + GUIDANCE * (x_["full"] - x_["uncond"])
        return out + LYRICS_GUIDANCE * (x_["full"] - x_["music"])

    @torch.no_grad()
    def separate_cached():
        return combine([model(x, t, condition_cache=c).sample for c in caches])

    @torch.no_grad()
    def separate_uncached():
        return combine(
            [
                model(
                    x,
                    t,
                    music=cond.music,
                    lyrics=cond.lyrics,
                    lyrics_active=cond.lyrics_active,
                    drop_music=torch.full((b,), dm),
                    drop_lyrics=torch.full((b,), dl),
                ).sample
                for dm, dl in flags
            ]
        )

    return {
        ("batched", True): lambda: predict_x0_guided(model, x, t, guided),
        ("separate", True): separate_cached,
        ("batched", False): lambda: predict_x0_guided(model, x, t, uncached),
        ("separate", False): separate_uncached,
    }


def matmul_gflops(dtype_name: str, n: int = 1024, reps: int = 20) -> float:
    """Best GFLOP/s of a plain (n x n) @ (n x n) matmul over ``reps`` runs: this machine's practical
    ceiling (the fastest run, because the shared machine's stalls only ever slow a run down)."""
    import torch

    dtype = {"fp32": torch.float32, "bf16": torch.bfloat16}[dtype_name]
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    for _ in range(3):
        a @ b
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - t)
    return 2 * n**3 / min(times) / 1e9


def flops_of(fn) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


# ------------------------------------------------------------------------------------ memory


def _status_kb(field: str) -> int:
    m = re.search(rf"{field}:\s+(\d+) kB", Path("/proc/self/status").read_text())
    return int(m.group(1)) if m else -1


def memory_worker(spec: str) -> int:
    """Subprocess entry: peak memory of one (config, B, T, dtype, mode, cache) step; prints JSON."""
    import gc

    import torch

    job = json.loads(spec)
    torch.set_num_threads(job["threads"])
    rss0 = _status_kb("VmRSS")
    model, x, cond = build(job["config"], job["batch"], job["frames"], job["dtype"])
    steps = make_steps(model, x, cond)
    fn = steps[(job["mode"], job["cache"])]
    # Only the chosen step's own state stays alive (the other mode's caches are dropped).
    del steps
    gc.collect()
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)  # hand freed heap pages back before the baseline
    except (OSError, AttributeError):
        pass
    before = _status_kb("VmRSS")
    try:
        Path("/proc/self/clear_refs").write_text("5")  # reset VmHWM to the current RSS
        reset = True
    except OSError:
        reset = False
    for _ in range(2):
        fn()
    peak = _status_kb("VmHWM")
    print(
        json.dumps(
            {
                "peak_rss_mb": peak / 1024,
                "rss_before_step_mb": before / 1024,
                "step_mb": (peak - before) / 1024 if reset else None,
                "model_and_inputs_mb": (before - rss0) / 1024,
                "hwm_reset": reset,
            }
        )
    )
    return 0


def measure_memory(job: dict) -> dict:
    env = {
        **os.environ,
        "OMP_NUM_THREADS": str(job["threads"]),
        "PYTHONPATH": str(REPO),
        # Every allocation >= 128 KiB gets its own mapping and goes back to the OS when freed, so the
        # resident size follows the live tensors (glibc's default keeps freed heap resident, and a
        # step would then reuse set-up memory without raising the peak).
        "MALLOC_MMAP_THRESHOLD_": "131072",
    }
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--memory-worker", json.dumps(job)],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"memory worker failed for {job}:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------------ timing


def time_config(model, x, cond, args) -> dict:
    """Side-by-side timing of the four (mode, cache) steps of one config."""
    import torch

    steps = make_steps(model, x, cond)
    out = {}
    with torch.no_grad():
        ref = steps[("batched", True)]().float()
        diffs = {
            f"{m}_{'cache' if c else 'nocache'}": float((fn().float() - ref).abs().max())
            for (m, c), fn in steps.items()
        }
    for cache in (True, False):
        pair = {m: steps[(m, cache)] for m in ("batched", "separate")}
        for fn in pair.values():  # warm-up (oneDNN primitives, allocator pools)
            fn()
        est = []
        for _ in range(3):  # the fastest of 3 pairs: a stall of the shared machine must not set the count
            t = time.perf_counter()
            pair["batched"]()
            pair["separate"]()
            est.append(time.perf_counter() - t)
        reps = int(
            min(
                args.max_repeats,
                max(args.min_repeats, round(args.seconds_per_mode / max(min(est) / 2, 1e-6))),
            )
        )
        times: dict[str, list[float]] = {m: [] for m in pair}
        for r in range(reps):
            order = ("batched", "separate") if r % 2 == 0 else ("separate", "batched")
            for m in order:
                t = time.perf_counter()
                pair[m]()
                times[m].append(time.perf_counter() - t)
        key = "cache" if cache else "nocache"
        med = {m: statistics.median(v) for m, v in times.items()}
        best = {m: min(v) for m, v in times.items()}
        flops = {m: flops_of(pair[m]) for m in pair}
        out[key] = {
            "repeats": reps,
            "batched_ms": med["batched"] * 1e3,
            "separate_ms": med["separate"] * 1e3,
            "ratio_batched_over_separate": med["batched"] / med["separate"],
            # Robust to the shared machine's stalls: the ratio of the fastest runs, and the median of
            # the per-pair ratios (each pair ran back to back).
            "ratio_of_fastest": best["batched"] / best["separate"],
            "median_pair_ratio": statistics.median(
                a / b for a, b in zip(times["batched"], times["separate"])
            ),
            "batched_ms_min": best["batched"] * 1e3,
            "separate_ms_min": best["separate"] * 1e3,
            "batched_ms_all": [round(v * 1e3, 3) for v in times["batched"]],
            "separate_ms_all": [round(v * 1e3, 3) for v in times["separate"]],
            "gflop_per_step": {m: flops[m] / 1e9 for m in flops},
            "gflops_per_s": {m: flops[m] / 1e9 / med[m] for m in flops},
        }
    out["max_abs_diff_vs_batched_cached"] = diffs
    return out


# ------------------------------------------------------------------------------------ table


def markdown_table(result: dict) -> str:
    def mb(m):
        return "-" if not m or m.get("step_mb") is None else f"{m['step_mb']:.1f} / {m['peak_rss_mb']:.0f}"

    def f(x, nd=2):
        return "-" if x is None else f"{x:.{nd}f}"

    out = [
        "| size | B | dtype | cache | batched ms (3B rows, 1 pass) | separate ms (3 x B rows) | ratio | "
        "ratio, fastest runs | GFLOP/s batched | step MB / peak RSS MB (batched) | (separate) |",
        "|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for c in result["configs"]:
        for key in ("cache", "nocache"):
            r = c[key]
            mem = c.get("memory", {})
            out.append(
                f"| {c['size']} | {c['batch']} | {c['dtype']} | {'yes' if key == 'cache' else 'no'} "
                f"| {r['batched_ms']:.1f} | {r['separate_ms']:.1f} | {r['ratio_batched_over_separate']:.2f} "
                f"| {f(r.get('ratio_of_fastest'))} | {r['gflops_per_s']['batched']:.0f} "
                f"| {mb(mem.get(f'batched_{key}'))} | {mb(mem.get(f'separate_{key}'))} |"
            )
    return "\n".join(out)


# ------------------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.memory_worker:
        return memory_worker(args.memory_worker)
    probe = MachineProbe()  # load average and CPU ticks at the start
    import torch

    torch.set_num_threads(args.threads)
    sizes = [s.strip() for s in args.sizes.split(",") if s.strip()]
    batches = [int(b) for b in args.batches.split(",") if b.strip()]
    dtypes = [d.strip() for d in args.dtypes.split(",") if d.strip()]
    configs = []
    size_info = {}
    ceiling = {dt: matmul_gflops(dt) for dt in dtypes}
    for size in sizes:
        cfg, src = size_config(size, args.model)
        if args.quick and size == "reference":
            cfg = {**cfg, "num_layers": 2}  # smoke test: the reference width, fewer layers
            src += " with num_layers=2 (--quick)"
        from justlmd.models.denoiser import LMDDenoiser

        size_info[size] = {
            "config": cfg,
            "source": src,
            "parameters": sum(p.numel() for p in LMDDenoiser(**cfg).parameters()),
        }
        for batch in batches:
            for dt in dtypes:
                model, x, cond = build(cfg, batch, args.frames, dt)
                t = time.perf_counter()
                res = time_config(model, x, cond, args)
                print(
                    f"  {size} B={batch} {dt}: cache {res['cache']['batched_ms']:.1f} vs "
                    f"{res['cache']['separate_ms']:.1f} ms (ratio {res['cache']['ratio_batched_over_separate']:.2f}); "
                    f"no cache {res['nocache']['batched_ms']:.1f} vs {res['nocache']['separate_ms']:.1f} ms "
                    f"({time.perf_counter() - t:.0f} s)",
                    flush=True,
                )
                configs.append({"size": size, "batch": batch, "dtype": dt, "frames": args.frames, **res})
                del model, x, cond
    if not args.no_memory:
        todo = configs[:1] if args.quick else configs
        for c in todo:
            c["memory"] = {}
            modes = (
                [("batched", True)]
                if args.quick
                else [(m, k) for m in ("batched", "separate") for k in (True, False)]
            )
            for mode, cache in modes:
                job = {
                    "config": size_info[c["size"]]["config"],
                    "batch": c["batch"],
                    "frames": c["frames"],
                    "dtype": c["dtype"],
                    "mode": mode,
                    "cache": cache,
                    "threads": args.threads,
                }
                c["memory"][f"{mode}_{'cache' if cache else 'nocache'}"] = measure_memory(job)
            print(f"  memory {c['size']} B={c['batch']} {c['dtype']}: done", flush=True)

    ref = [c for c in configs if c["size"] == "reference"]
    ratios = {
        f"B={c['batch']} {c['dtype']} {k}": c[k]["ratio_batched_over_separate"]
        for c in ref
        for k in ("cache", "nocache")
    }
    target = {
        "description": "reference size: batched guidance step <= 0.6x the time of the separate passes",
        "threshold_ratio": TARGET_RATIO,
        "ratios": ratios,
        "met_all": bool(ratios) and all(v <= TARGET_RATIO for v in ratios.values()),
        "best": min(ratios.values()) if ratios else None,
        "worst": max(ratios.values()) if ratios else None,
    }
    result = {
        "benchmark": "denoiser",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "quick": args.quick,
        "machine": probe.info(
            torch=torch.__version__, torch_threads=torch.get_num_threads(), bf16_matmul_hw=_cpu_flags()
        ),
        "settings": {
            "guidance_scale": GUIDANCE,
            "lyrics_guidance_scale": LYRICS_GUIDANCE,
            "timestep": TIMESTEP,
            "frames": args.frames,
            "rows_per_sample": 3,
            "bf16": "model.to(torch.bfloat16), inputs bf16, guidance combined in fp32",
            "memory": "fresh subprocess per config; VmHWM reset after setup; step_mb = peak - RSS before steps",
        },
        "matmul_gflops_1024": ceiling,
        "sizes": size_info,
        "configs": configs,
        "target": target,
    }
    from justlmd.lmd_dataset.core.io_utils import atomic_path

    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp:
        tmp.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nDenoiser step benchmark ({args.frames} frames, {torch.get_num_threads()} threads)\n")
    print("plain 1024^3 matmul: " + ", ".join(f"{k} {v:.0f} GFLOP/s" for k, v in ceiling.items()))
    for s, info in size_info.items():
        print(f"{s}: {info['parameters'] / 1e6:.2f} M parameters ({info['source']})")
    print()
    print(markdown_table(result))
    if ratios:
        print(
            f"\ntarget: reference batched/separate <= {TARGET_RATIO}: measured {target['best']:.2f} .. "
            f"{target['worst']:.2f} -> {'met' if target['met_all'] else 'MISSED'}"
        )
    print(f"{probe.summary()}; wrote {args.out}")
    return 0


def _cpu_flags() -> list[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return []
    flags = set(re.search(r"^flags\s*:(.*)$", text, re.M).group(1).split()) if "flags" in text else set()
    return sorted(f for f in flags if f in {"avx512_bf16", "amx_bf16", "amx_tile", "avx512f", "avx2"})


if __name__ == "__main__":
    sys.exit(main())
