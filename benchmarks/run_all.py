"""Run every JustLMD benchmark, print the tables and write ``benchmarks/results/SUMMARY.md``.

Runs, each in its own process (so each starts cold and sets its own threads):
``bench_music.py``, ``bench_denoiser.py``, ``bench_generate.py``, ``bench_train.py`` and
``bench_data.py``; each writes its ``benchmarks/results/<name>.json``. Then the summary (machine
description, every table, the targets and by how much they were met or missed) is written to
``SUMMARY.md`` next to them, ready for the README's Performance section.

    python benchmarks/run_all.py                       # everything (about 30-40 min on 2 cores)
    python benchmarks/run_all.py --quick               # smoke test; results in a temp folder
    python benchmarks/run_all.py --only generate,denoiser
    python benchmarks/run_all.py --summary-only        # rewrite SUMMARY.md from the JSON files
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

BENCHES = ("music", "denoiser", "generate", "train", "data")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    p.add_argument("--only", default=",".join(BENCHES), help=f"comma list from {', '.join(BENCHES)}")
    p.add_argument("--skip", default="", help="comma list of benchmarks to leave out")
    p.add_argument(
        "--quick", action="store_true", help="every benchmark's --quick (results in a temp folder)"
    )
    p.add_argument(
        "--results-dir", type=Path, default=None, help="default benchmarks/results (--quick: a temp folder)"
    )
    p.add_argument(
        "--summary-only", action="store_true", help="do not run; rewrite SUMMARY.md from the JSON files"
    )
    p.add_argument(
        "--random-weights",
        action="store_true",
        help="bench_generate with a random-weight model (speed only) when no bundled model exists",
    )
    p.add_argument(
        "--extra",
        action="append",
        default=[],
        metavar="NAME:ARGS",
        help="extra arguments for one benchmark, e.g. --extra 'generate:--ddpm-max-seconds 40'",
    )
    return p.parse_args(argv)


# ------------------------------------------------------------------------------------ machine


def machine_description() -> dict:
    import torch

    cpuinfo = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").is_file() else ""
    model = re.search(r"^model name\s*:\s*(.+)$", cpuinfo, re.M)
    flags = re.search(r"^flags\s*:(.*)$", cpuinfo, re.M)
    flags_set = set(flags.group(1).split()) if flags else set()
    meminfo = Path("/proc/meminfo").read_text() if Path("/proc/meminfo").is_file() else ""
    mem = re.search(r"^MemTotal:\s+(\d+) kB", meminfo, re.M)
    return {
        "cpu_model": model.group(1).strip() if model else platform.processor() or platform.machine(),
        "logical_cpus": os.cpu_count(),
        "usable_cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "cpu_flags": sorted(
            f for f in flags_set if f in {"avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile"}
        ),
        "ram_gib": round(int(mem.group(1)) / 1024**2, 1) if mem else None,
        "os": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


# ------------------------------------------------------------------------------------ running


def bench_command(name: str, args: argparse.Namespace, out: Path) -> list[str]:
    cmd = [sys.executable, str(HERE / f"bench_{name}.py"), "--out", str(out)]
    if name == "data":
        if args.quick:
            cmd += ["--repeats", "1"]  # bench_data has no --quick; one repeat is its lightest run
    elif args.quick:
        cmd.append("--quick")
    if name == "generate" and args.random_weights:
        cmd.append("--random-weights")
    for extra in args.extra:
        key, _, rest = extra.partition(":")
        if key == name:
            cmd += rest.split()
    return cmd


def run_bench(name: str, args: argparse.Namespace, results: Path) -> dict:
    out = results / f"{name}.json"
    cmd = bench_command(name, args, out)
    print(f"\n=== {name}: {' '.join(cmd)}", flush=True)
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "PYTHONPATH": str(REPO)}
    if name == "data":
        env.setdefault("OMP_NUM_THREADS", "1")  # bench_data's own convention
    t = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=REPO)
    return {"name": name, "rc": proc.returncode, "wall_s": time.perf_counter() - t}


# ------------------------------------------------------------------------------------ summary


def _load(results: Path, name: str) -> dict | None:
    path = results / f"{name}.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        return None


def _loads(d: dict) -> str:
    m = d.get("machine", {})
    a = m.get("load_average_start") or m.get("load_average_at_start")
    b = m.get("load_average_end")
    if not a:
        return ""
    end = f", end {b[0]:.2f}" if b else ""
    steal = m.get("cpu_steal_share")
    stolen = f"; {steal:.1%} of CPU time stolen by the hypervisor" if steal is not None else ""
    return f"load average (1 min) at start {a[0]:.2f}{end}{stolen}"


def data_tables(d: dict) -> str:
    out = [
        f"Build, seconds per minute of motion ({d['motion_minutes']:.2f} min; {d.get('audio', '')})",
        "",
        "| config | rows | cold | warm | cached | export s | MB |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for c, r in d["build"].items():
        out.append(
            f"| {c} | {r['rows']} | {r['cold_s_per_motion_min']:.2f} | {r['warm_s_per_motion_min']:.2f} "
            f"| {r['cached_s_per_motion_min']:.3f} | {r['export_s']:.2f} | {r['export_mb']:.1f} |"
        )
    out += [
        "",
        "`datasets.load_dataset` on the Parquet export, rows/s (train split)",
        "",
        "| config | rows | first load + pass | python | numpy | streaming | streaming numpy |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for c, r in d["load"].items():
        out.append(
            f"| {c} | {r['rows']} | {r['first_load_and_pass_rows_per_s']:.1f} | {r['python_rows_per_s']:.1f} "
            f"| {r['numpy_rows_per_s']:.1f} | {r['streaming_rows_per_s']:.1f} | {r['streaming_numpy_rows_per_s']:.1f} |"
        )
    return "\n".join(out)


def generate_verdict(g: dict) -> str:
    t = g.get("target", {})
    x = t.get("measured_realtime_x")
    if x is None:
        return "Target (DDIM 50 on the 30 s song >= 10x real time): not measured in this run."
    row = next(
        r
        for r in g["rows"]
        if r["scheduler"] == "ddim" and r["steps"] == 50 and abs(r["song_seconds"] - 30) < 15
    )
    song = next(s for s in g["songs"] if s["name"] == row["song"])
    b = song["breakdown"]
    fixed = b["load_audio_s"] + b["music_features_s"] + b["lyrics_s"]
    text = (
        f"Target: the default sampler (DDIM 50, guidance 2, lyrics guidance 1) >= 10x real time for the 30 s "
        f"song. Measured {x:.1f}x ({row['median_s']:.2f} s for {row['dance_seconds']:.1f} s of dance): "
    )
    if t.get("met"):
        return text + f"met, with {x / 10.0:.2f}x margin."
    need = row["dance_seconds"] / 10.0
    text += (
        f"MISSED by {(10.0 - x) / 10.0:.1%} ({row['median_s']:.2f} s against the {need:.2f} s allowed; "
        f"runs {', '.join(f'{v:.2f}' for v in row['runs_s'])} s). Of the run, audio decode + music features + "
        f"lyrics encoding take {fixed:.2f} s ({fixed / row['median_s']:.0%})"
    )
    den = row.get("denoiser_s_median")
    if den is not None:
        rest = row["median_s"] - fixed - den
        text += (
            f", the denoiser's forward passes {den:.2f} s ({den / row['median_s']:.0%}; "
            f"{row['denoiser_calls_per_run']} calls), and the remaining {rest:.2f} s ({rest / row['median_s']:.0%}) "
            "the window slicing and blending, the scheduler steps, decoding and forward kinematics."
        )
    else:
        text += (
            f"; the other {row['median_s'] - fixed:.2f} s are the 50 guided steps over the song's windows."
        )
    return text


def denoiser_verdict(d: dict) -> str:
    t = d.get("target", {})
    ratios = t.get("ratios") or {}
    if not ratios:
        return "Target (reference batched/separate <= 0.6): not measured in this run."
    lines = [
        "Target: at the reference size the batched guidance step takes <= 0.6x the time of the separate "
        f"passes. Measured {t['best']:.2f} .. {t['worst']:.2f}x over batch/dtype/cache:"
    ]
    ref = [c for c in d["configs"] if c["size"] == "reference"]
    for c in ref:
        for key in ("cache", "nocache"):
            r = c[key]
            v = r["ratio_batched_over_separate"]
            verdict = "met" if v <= 0.6 else f"MISSED by {v - 0.6:.2f} ({(v - 0.6) / 0.6:.0%} over)"
            lines.append(
                f"- B={c['batch']} {c['dtype']} {'cached' if key == 'cache' else 'uncached'}: "
                f"{r['batched_ms']:.0f} vs {r['separate_ms']:.0f} ms = {v:.2f} -> {verdict}; "
                f"{r['gflops_per_s']['batched']:.0f} vs {r['gflops_per_s']['separate']:.0f} GFLOP/s"
                + (
                    f"; fastest runs {r['ratio_of_fastest']:.2f}, median of back-to-back pairs "
                    f"{r['median_pair_ratio']:.2f}"
                    if "ratio_of_fastest" in r
                    else ""
                )
            )
    missed = [(c, k) for c in ref for k in ("cache", "nocache") if c[k]["ratio_batched_over_separate"] > 0.6]
    if missed:
        lines.append(
            "Why: the batched pass does exactly the arithmetic of the three separate passes (same GFLOP); it can "
            "only save what each avoided call costs beyond its arithmetic (Python and module dispatch, per-call "
            "set-up, re-reading the weights) plus what larger matrices gain in efficiency. With separate time S "
            "and batched time B the saving per avoided call is (S - B) / 2, and B <= 0.6 S needs it to be >= 60% "
            "of one separate pass (S / 3). Measured:"
        )
    ceiling = d.get("matmul_gflops_1024") or {}
    for c, k in missed:
        r = c[k]
        s_ms, b_ms = r["separate_ms"], r["batched_ms"]
        saving = (s_ms - b_ms) / 2
        line = (
            f"- B={c['batch']} {c['dtype']} {'cached' if k == 'cache' else 'uncached'}: saving per call "
            f"{saving:.1f} ms = {saving / (s_ms / 3):.0%} of one separate pass ({s_ms / 3:.1f} ms); the rest "
            f"is {r['gflop_per_step']['batched']:.1f} GFLOP per step that grows with the rows"
        )
        peak = ceiling.get(c["dtype"])
        if peak:
            line += (
                f", run at {r['gflops_per_s']['separate'] / peak:.0%} (separate) and "
                f"{r['gflops_per_s']['batched'] / peak:.0%} (batched) of a plain 1024^3 {c['dtype']} matmul "
                f"({peak:.0f} GFLOP/s)"
            )
        lines.append(line + ".")
    if missed and ceiling:
        for dt in sorted({c["dtype"] for c, _ in missed}):
            share = [
                c[k]["gflops_per_s"][m] / ceiling[dt]
                for c, k in missed
                if c["dtype"] == dt and dt in ceiling
                for m in ("separate", "batched")
            ]
            if not share:
                continue
            lines.append(
                f"In {dt} these passes run at {min(share):.0%}..{max(share):.0%} of the plain matmul rate"
                + (
                    ": the matrix products already keep the 2 cores busy, and that work grows with the rows."
                    if min(share) >= 0.45
                    else ": far below it, so much of a pass goes to work outside the large matrix products (layer "
                    "norms, softmax, rotary embeddings, element-wise FiLM) or to products too small for the matrix "
                    "units; that work also grows with the rows."
                )
            )
        lines.append(
            "So at the reference size most of a pass scales with the number of rows and batching the three "
            "guidance rows cannot reach 0.6x on this CPU; at the bundled size, where a pass is small and its "
            "fixed cost weighs more, it reaches the ratios in its rows above. On a GPU small passes are bound "
            "by kernel launches and batching should matter more (not measured: no GPU was lent)."
        )
    return "\n".join(lines)


def write_summary(results: Path, machine: dict, runs: list[dict]) -> Path:
    import bench_denoiser
    import bench_generate
    import bench_music
    import bench_train

    parts = [
        "# JustLMD benchmarks",
        "",
        f"Machine: {machine['cpu_model']}, {machine['logical_cpus']} logical CPUs "
        f"({machine['usable_cpus']} usable; flags {', '.join(machine['cpu_flags']) or 'n/a'}), "
        f"{machine['ram_gib']} GiB RAM, {machine['os']}, Python {machine['python']}, torch {machine['torch']}; "
        f"summary written {machine['date']}. "
        + (f"GPU: {machine['gpu']}." if machine["gpu"] else "No GPU: every figure is CPU only."),
        "",
        "The machine is a shared 2-vCPU virtual machine whose speed drifts with its host's load: the same "
        "work can cost 1.5x the CPU seconds from one run to the next, which neither the load average nor "
        "the stolen time fully shows. Each section gives both, for its own run. Comparisons are therefore "
        "ratios measured side by side in one run; absolute times are this machine's at that moment.",
        "",
    ]
    if runs:
        parts += [
            "Run: " + ", ".join(f"{r['name']} {r['wall_s'] / 60:.1f} min (rc {r['rc']})" for r in runs),
            "",
        ]
    g = _load(results, "generate")
    if g:
        parts += [
            "## End-to-end generation",
            "",
            f"Model: {g['model']['source']} ({g['model']['denoiser_parameters'] / 1e6:.2f} M parameters); "
            f"{g['machine']['torch_threads']} torch threads; {g['date']}; {_loads(g)}. "
            "Songs: LMD-Synth (synthetic), synth seeds "
            + ", ".join(str(s["synth_seed"]) for s in g["songs"])
            + ". Audio + LRC in, SMPL out; music features and lyrics encoding included, model load excluded. "
            "realtime x = seconds of dance per wall-clock second (median of the runs). BAS: music beats from "
            "the BEAT feature column, Bailando direction, per 5 s segment; PFC per 5 s segment (lower is better); "
            "gesture acc: lyric-gesture accuracy per song (chance 0.125)."
            + (" RANDOM weights: quality columns n/a." if g["model"]["random_weights"] else ""),
            "",
            bench_generate.markdown_table(g),
            "",
        ]
        for s in g["songs"]:
            b = s["breakdown"]
            parts.append(
                f"- {s['name']}: {s['audio_seconds']:.1f} s audio, {s['tempo']:.0f} BPM, {s['keyword_lines']} keyword "
                f"lines; per run: load {b['load_audio_s']:.2f} s, music features {b['music_features_s']:.2f} s, "
                f"lyrics encoding {b['lyrics_s']:.2f} s."
            )
        if any(r["scheduler"] == "ddpm" for r in g["rows"]):
            parts.append(
                f"- DDPM rows: {g['settings']['ddpm_repeats']} timed run(s) each (other rows "
                f"{g['settings']['repeats']}), after the per-song warm-up."
            )
        parts += ["", generate_verdict(g), ""]
        again = _load(results, "generate_rerun")
        if again:
            parts += [
                f"Rerun ({again['date']}; {_loads(again)}; `generate_rerun.json`, with the time inside the "
                "denoiser): same seeds and dances, this machine's speed at that moment:",
                "",
                bench_generate.markdown_table({"rows": again["rows"]}),
                "",
                generate_verdict(again),
                "",
            ]
    d = _load(results, "denoiser")
    if d:
        parts += [
            "## Denoiser step",
            "",
            "One guided step (guidance 2 + lyrics guidance 1 = 3 predictions per sample) at "
            f"{d['settings']['frames']} frames: one batched pass over 3B rows against 3 separate passes of B rows, "
            f"timed alternately in one loop; {d['machine']['torch_threads']} threads; {d['date']}; {_loads(d)}. "
            "Sizes: "
            + "; ".join(f"{k} {v['parameters'] / 1e6:.2f} M ({v['source']})" for k, v in d["sizes"].items())
            + ". bf16 = model cast with .to(torch.bfloat16). Memory: fresh process per configuration, "
            "'step MB' = peak RSS during two steps minus the RSS before them.",
            "",
            bench_denoiser.markdown_table(d),
            "",
            denoiser_verdict(d),
            "",
        ]
    m = _load(results, "music")
    if m:
        parts += [
            "## Music features",
            "",
            f"{m['audio_seconds']:.1f} s of audio ({m['audio']}), {m['machine']['threads']} threads; "
            f"{m['date']}; {_loads(m)}. load_audio {m['cold']['load_audio_s']:.2f} s. librosa loads its "
            "submodules lazily, so their import shows in the first call.",
            "",
            bench_music.markdown_table(m),
            "",
        ]
    t = _load(results, "train")
    if t:
        s = t["settings"]
        parts += [
            "## Training throughput (CPU)",
            "",
            f"Global batch {s['global_batch']}, {s['steps']} steps ({s['skipped_steps']} skipped), median of "
            f"{s['rounds']} round(s), model {s['model']}; {t['data']['songs']} LMD-Synth songs "
            f"({t['data']['audio_seconds'] / 60:.1f} min, synthetic); {t['date']}; {_loads(t)}.",
            "",
            bench_train.markdown_table(t),
            "",
        ]
        parts += [f"- {k}: {v:.2f}x" for k, v in t["ratios"].items() if v is not None]
        parts.append("")
    da = _load(results, "data")
    if da:
        parts += ["## Data", "", f"{da['date']}; {_loads(da)}.", "", data_tables(da), ""]
    parts += [
        "## GPU",
        "",
        "No GPU was lent to this task (the device tool reported it as not drawn), so there are no GPU figures.",
        "",
    ]
    path = results / "SUMMARY.md"
    from justlmd.lmd_dataset.core.io_utils import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(parts))
    return path


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    results = args.results_dir or (
        Path(tempfile.gettempdir()) / "justlmd-bench-quick" if args.quick else HERE / "results"
    )
    results.mkdir(parents=True, exist_ok=True)
    selected = [n.strip() for n in args.only.split(",") if n.strip()]
    skipped = {n.strip() for n in args.skip.split(",") if n.strip()}
    for n in [*selected, *skipped]:
        if n not in BENCHES:
            raise SystemExit(f"unknown benchmark {n!r}; choose from {', '.join(BENCHES)}")
    runs = []
    if not args.summary_only:
        for name in selected:
            if name not in skipped:
                runs.append(run_bench(name, args, results))
    path = write_summary(results, machine_description(), runs)
    print("\n" + path.read_text())
    print(f"wrote {path}")
    return 1 if any(r["rc"] != 0 for r in runs) else 0


if __name__ == "__main__":
    sys.exit(main())
