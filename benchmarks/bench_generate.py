"""Benchmark: end-to-end dance generation speed and quality, per sampler.

An audio file and its LRC go in, SMPL motion comes out (``LMDPipeline.__call__`` with the default
output: audio decoding, the 35-d music features, lyrics encoding, windowed sampling, decoding and
forward kinematics all included; the one-time model load and the MiniLM load are excluded by a
warm-up run per song, and the lyrics encoder's cache is cleared before every timed run so lyrics
encoding is always paid). The songs are LMD-Synth songs made by the project's synth in a temporary
folder, with seeds that are not the training set's (the bundled model was trained on seed 0).

Reported per (song, sampler, steps): median wall seconds of the timed runs, seconds of dance per
wall-clock second (``realtime x``), CPU seconds, and the quality of the generated dances:

* BAS, Bailando's direction (mean over music beats, sigma^2 = 9), music beats from the BEAT column
  of the music features (``justlmd.lmd_dataset.core.music.music_features_at``), per 5 s segment as
  ``justlmd evaluate`` scores it;
* PFC (EDGE), mean over 5 s segments (lower is better);
* lyric-gesture accuracy on the whole song from the ``synth.json`` lines (LMD-Synth ground truth).

Timed run ``r`` uses generator seed ``r``, so the quality columns average over the runs' dances.
Rows are timed round-robin (round 1 of every row, then round 2, ...), so the machine's load
drifts over all rows alike. The ground truth (the synth's own dance) is scored the same way.

Target: the default sampler (DDIM 50 steps, the model's own guidance: 2 / lyrics 1 unless its folder sets
its own, `sampler_defaults`) at least 10x faster than real time for the 30 s song.

    python benchmarks/bench_generate.py                  # bundled model, 30 s + 180 s songs
    python benchmarks/bench_generate.py --quick          # seconds: short song, few steps
    python benchmarks/bench_generate.py --random-weights # speed only (quality columns n/a)
    python benchmarks/bench_generate.py --seconds 30 --samplers ddim:50 --threads 1,2 --busy
                                                         # threads, beside a competing process
"""

from __future__ import annotations

import argparse
import json
import os
import resource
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

from _machine import MachineProbe  # noqa: E402  (benchmarks/ is on sys.path: the script's folder)

BUNDLED = REPO / "pipelines" / "pretrained" / "lmd-synth-tiny"
BUNDLED_CONFIG = REPO / "pipelines" / "configs" / "lmd_synth_tiny.yaml"
DEFAULT_SAMPLERS = "ddpm:1000,ddim:50,ddim:20,dpmsolver:20,dpmsolver:10,unipc:10"
QUICK_SAMPLERS = "ddpm:40,ddim:8,dpmsolver:4,unipc:4"
SAMPLER_NAMES = {
    "ddpm": "DDPM",
    "ddim": "DDIM",
    "dpmsolver": "DPMSolverMultistep",
    "unipc": "UniPC",
    "student": "distilled student",  # --student DIR, its own scheduler, guidance folded in
}
SEGMENT = 150  # frames: the 5 s segments of justlmd evaluate
TARGET_REALTIME = 10.0
TARGET_STUDENT_REALTIME = 50.0


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    p.add_argument("--model", type=Path, default=BUNDLED, help=f"pipeline folder (default {BUNDLED})")
    p.add_argument(
        "--student",
        type=Path,
        default=None,
        help="a distilled student's pipeline folder; rows 'student:N' in --samplers time it "
        "(default samplers then add student:4,student:2,student:1)",
    )
    p.add_argument(
        "--random-weights",
        action="store_true",
        help="time a randomly initialised denoiser of the model's config (speed only; quality n/a)",
    )
    p.add_argument("--seconds", default="30,180", help="song lengths to generate (default 30,180)")
    p.add_argument("--seed", type=int, default=90210, help="synth seed of the first song (+1 per song)")
    p.add_argument(
        "--samplers",
        default=DEFAULT_SAMPLERS,
        help=f"name:steps[@START-END][:g=G][:gl=GL] list; @START-END guides only that fraction of the steps "
        f"(guidance_start / guidance_end), g= / gl= the guidance scales of that row (default: --guidance, "
        f"--lyrics-guidance, else the model's own) (default {DEFAULT_SAMPLERS})",
    )
    p.add_argument("--repeats", type=int, default=3, help="timed runs per row after the warm-up (median)")
    p.add_argument("--ddpm-repeats", type=int, default=1, help="timed runs for DDPM rows (default 1)")
    p.add_argument(
        "--ddpm-max-seconds",
        type=float,
        default=None,
        help="skip DDPM rows for songs longer than this (default: run them on every song)",
    )
    p.add_argument(
        "--guidance", type=float, default=None, help="guidance scale (default: the model's own, else 2)"
    )
    p.add_argument(
        "--lyrics-guidance",
        type=float,
        default=None,
        help="lyrics guidance (default: the model's own, else 1)",
    )
    p.add_argument(
        "--threads",
        default="auto",
        help="torch intra-op threads for sampling: 'auto' (the pipeline's choice, "
        "justlmd.pipelines.threads) or a comma list, one set of rows each (e.g. 1,2)",
    )
    p.add_argument(
        "--busy",
        action="store_true",
        help="time every row beside one competing CPU-bound process (a busy machine)",
    )
    p.add_argument("--quick", action="store_true", help="a 12 s song, few steps, one run: a smoke test")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "generate.json")
    args = p.parse_args(argv)
    try:
        args.thread_counts = [t if t == "auto" else int(t) for t in args.threads.split(",") if t.strip()]
    except ValueError:
        p.error(f"--threads: 'auto' or whole numbers separated by commas, got {args.threads!r}")
    if args.student is not None and "student" not in args.samplers:
        args.samplers += ",student:4,student:2,student:1" if not args.quick else ",student:2"
    if args.quick:
        args.seconds = "12"
        if args.samplers == DEFAULT_SAMPLERS:
            args.samplers = QUICK_SAMPLERS
        args.repeats = 1
    return args


def parse_samplers(spec: str) -> list[tuple[str, int, tuple[float, float] | None, dict[str, float]]]:
    """``name:steps[@START-END][:g=G][:gl=GL]`` items -> (name, steps, guided interval or None for
    the model's own, ``{"guidance_scale", "lyrics_guidance_scale"}`` as given)."""
    rows = []
    for item in spec.split(","):
        name, _, rest = item.strip().partition(":")
        steps, *opts = rest.split(":")
        steps, _, interval = steps.partition("@")
        expected = f"expected name:steps[@START-END][:g=G][:gl=GL] with name in {list(SAMPLER_NAMES)}"
        if name.lower() not in SAMPLER_NAMES or not steps.isdigit() or int(steps) < 1:
            raise SystemExit(f"--samplers: bad item {item!r}; {expected}")
        gi = None
        if interval:
            lo, _, hi = interval.partition("-")
            try:
                gi = (float(lo), float(hi))
            except ValueError:
                raise SystemExit(f"--samplers: bad guided interval in {item!r}; {expected}") from None
            if not 0.0 <= gi[0] < gi[1] <= 1.0 or name.lower() == "student":
                raise SystemExit(
                    f"--samplers: {item!r}: the interval needs 0 <= START < END <= 1 (not for a student)"
                )
        scales: dict[str, float] = {}
        for o in opts:
            key, _, value = o.partition("=")
            arg = {"g": "guidance_scale", "gl": "lyrics_guidance_scale"}.get(key)
            try:
                if arg is None or name.lower() == "student":
                    raise ValueError
                scales[arg] = float(value)
            except ValueError:
                raise SystemExit(
                    f"--samplers: bad option {o!r} in {item!r} (not for a student); {expected}"
                ) from None
        rows.append((name.lower(), int(steps), gi, scales))
    return rows


def _own_label(row: dict, pipe) -> str:
    """What a row that leaves the guidance to the model samples with, when the model sets its own."""
    st = row.get("settings")
    if (
        row["name"] == "student"
        or row["scales"]
        or row["guidance_interval"]
        or not pipe.sampler_defaults
        or not st
    ):
        return ""
    return (
        f" (the model's own: guidance {st['guidance_scale']:g}, lyrics {st['lyrics_guidance_scale']:g}, "
        f"guided {st['guidance_start']:g}-{st['guidance_end']:g})"
    )


class ForwardTimer:
    """Wall seconds spent inside a module's forward (pre/post hooks), to split a generation run
    into the denoiser and everything around it (features, window blending, scheduler, FK)."""

    def __init__(self, module) -> None:
        self.seconds, self.calls, self._t = 0.0, 0, 0.0
        module.register_forward_pre_hook(self._pre)
        module.register_forward_hook(self._post)

    def reset(self) -> None:
        self.seconds, self.calls = 0.0, 0

    def _pre(self, module, args) -> None:
        self._t = time.perf_counter()

    def _post(self, module, args, output) -> None:
        self.seconds += time.perf_counter() - self._t
        self.calls += 1


def _start_competitor():
    """One CPU-bound process (a pure-Python loop) standing for another job on the machine; the
    caller kills it."""
    import atexit
    import subprocess

    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    atexit.register(proc.kill)  # also when a row fails
    return proc


def _cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


# ------------------------------------------------------------------------------------ songs


def make_songs(root: Path, seconds: list[float], seed: int) -> list[dict]:
    """LMD-Synth songs (synthetic) of about ``seconds`` each; returns their facts and ground truth."""
    from justlmd.lmd_dataset.core.easymocap import load_smplfull
    from justlmd.lmd_dataset.core.motion import smplfit_to_motion
    from justlmd.lmd_dataset.synth.generate import generate_song

    songs = []
    for k, sec in enumerate(seconds):
        d = root / f"song{k}_{sec:g}s"
        t = time.perf_counter()
        generate_song(d, seed=seed + k, duration_s=sec)
        synth_s = time.perf_counter() - t
        truth = json.loads((d / "synth.json").read_text())
        motion = smplfit_to_motion(load_smplfull(d / "smplfull.json"))
        songs.append(
            {
                "name": d.name,
                "dir": d,
                "requested_seconds": sec,
                "seed": seed + k,
                "truth": truth,
                "gt_motion": motion,
                "synth_s": synth_s,
            }
        )
    return songs


# ------------------------------------------------------------------------------------ model


def load_model(path: Path, random_weights: bool, songs: list[dict]):
    """The pipeline to time: ``path`` as saved, or a random denoiser of its config."""
    import torch

    from justlmd.lmd_dataset.core.music import load_audio, music_features
    from justlmd.lmd_dataset.normalizer import MotionNormalizer
    from justlmd.models.denoiser import LMDDenoiser
    from justlmd.models.diffusion import make_scheduler
    from justlmd.pipelines.pipeline_lmd import LMDPipeline, load_pipeline

    have = (path / "model_index.json").is_file()
    if not have and not random_weights:
        raise SystemExit(
            f"bench_generate: no pipeline at {path} (model_index.json missing); pass --model DIR, or "
            "--random-weights for speed rows only"
        )
    if have:
        pipe = load_pipeline(path)
        source = str(path)
        if random_weights:
            torch.manual_seed(0)
            pipe.register_modules(denoiser=LMDDenoiser.from_config(pipe.denoiser.config).eval())
            source += " (config only: RANDOM weights)"
        return pipe, source
    # No saved pipeline: the bundled training config's denoiser, random weights, normalisers
    # fitted on the benchmark songs (their ranges only matter for decoding, not for the timing).
    import yaml

    cfg = yaml.safe_load(BUNDLED_CONFIG.read_text())["model"]
    torch.manual_seed(0)
    model = LMDDenoiser.from_preset(cfg["preset"], **(cfg.get("overrides") or {})).eval()
    motion = np.concatenate([s["gt_motion"].features() for s in songs])
    music = []
    for s in songs:
        y, sr = load_audio(s["dir"] / "audio.wav")
        music.append(music_features(y, sr))
    pipe = LMDPipeline(
        model,
        make_scheduler("ddim"),
        MotionNormalizer(motion.shape[-1]).fit(motion),
        MotionNormalizer(music[0].shape[-1]).fit(np.concatenate(music)),
    )
    return pipe, f"{BUNDLED_CONFIG} (preset {cfg['preset']}): RANDOM weights, no saved pipeline"


def set_sampler(pipe, name: str) -> None:
    from justlmd.models.diffusion import make_scheduler

    # Keep the trained noise schedule; only the sampler changes (as justlmd generate --scheduler).
    cfg = pipe.scheduler.config
    keep = ("num_train_timesteps", "beta_schedule", "beta_start", "beta_end", "trained_betas")
    pipe.scheduler = make_scheduler(name, **{k: cfg[k] for k in keep if k in cfg})


# ------------------------------------------------------------------------------------ metrics


def song_quality(joints: np.ndarray, beat_col: np.ndarray, lines: list[dict], t0: float) -> dict:
    """BAS / PFC over 5 s segments and lyric-gesture accuracy over the song (``t0``: audio time of
    frame 0). ``beat_col``: the BEAT column of the music features for the same frames."""
    from justlmd.lmd_dataset.core.metrics import (
        beat_align_score,
        lyric_gesture_accuracy,
        physical_foot_contact,
    )

    n = joints.shape[0]
    starts = list(range(0, n - SEGMENT + 1, SEGMENT)) or [0]
    bas, pfc = [], []
    for s in starts:
        seg = joints[s : s + SEGMENT].astype(np.float64)
        beats = np.flatnonzero(beat_col[s : s + SEGMENT] > 0.5)
        if len(beats):
            bas.append(beat_align_score(seg, beats))
        pfc.append(physical_foot_contact(seg))
    return {
        "bas": float(np.mean(bas)) if bas else None,
        "pfc": float(np.mean(pfc)),
        "gesture_acc": lyric_gesture_accuracy(joints.astype(np.float64), lines, t0=t0),
        "segments": len(starts),
    }


def _mean(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


# ------------------------------------------------------------------------------------ table


def markdown_table(result: dict) -> str:
    """The rows of a generate.json as a Markdown table."""

    def f(x, nd):
        return "n/a" if x is None else f"{x:.{nd}f}"

    out = [
        "| song | sampler | steps | threads | machine | runs | median s | in denoiser s | realtime x | BAS | PFC | gesture acc |",
        "|---|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in result["rows"]:
        threads = (
            f"{r.get('threads', '?')} ({r.get('threads_used', '?')})"
            if r.get("threads") == "auto"
            else r.get("threads", "?")
        )
        machine = "busy" if r.get("busy") else "quiet"
        out.append(
            f"| {r['song_seconds']:.0f} s | {r['sampler']} | {r['steps']} | {threads} | {machine} | {r['runs']} | {r['median_s']:.2f} "
            f"| {f(r.get('denoiser_s_median'), 2)} | {r['realtime_x']:.2f} | {f(r['bas'], 3)} | {f(r['pfc'], 4)} "
            f"| {f(r['gesture_acc'], 3)} |"
        )
    for g in result.get("ground_truth", []):
        out.append(
            f"| {g['song_seconds']:.0f} s | ground truth (synth) | - | - | - | - | - | - | - | {f(g['bas'], 3)} "
            f"| {f(g['pfc'], 4)} | {f(g['gesture_acc'], 3)} |"
        )
    return "\n".join(out)


# ------------------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    samplers = parse_samplers(args.samplers)
    seconds = [float(s) for s in args.seconds.split(",") if s.strip()]
    probe = MachineProbe()  # load average and CPU ticks at the start
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    from justlmd.lmd_dataset.core.music import BEAT, EXCERPT_CONTEXT_S, load_audio, music_features_at
    from justlmd.lmd_dataset.core.skeleton import FPS

    with tempfile.TemporaryDirectory(prefix="justlmd-bench-gen-") as tmp:
        songs = make_songs(Path(tmp), seconds, args.seed)
        # The synth pins torch to one thread: give it back the machine's default; each row then
        # sets the pipeline's own num_threads ("auto" or a count).
        torch.set_num_threads(os.cpu_count() or 1)
        pipe, source = load_model(args.model, args.random_weights, songs)
        student = None
        if args.student is not None:
            from justlmd.pipelines.pipeline_lmd import load_pipeline

            student = load_pipeline(args.student)
            if not student.distillation:
                raise SystemExit(f"bench_generate: --student {args.student} is not a distilled pipeline")
            student.set_progress_bar_config(disable=True)
            student_timer = ForwardTimer(student.denoiser)
        elif any(name == "student" for name, *_ in samplers):
            raise SystemExit("bench_generate: 'student:N' rows need --student DIR")
        # Random weights say nothing about quality; --quick still scores them to exercise the code.
        quality = not args.random_weights or args.quick
        pipe.set_progress_bar_config(disable=True)
        timer = ForwardTimer(pipe.denoiser)
        n_params = sum(p.numel() for p in pipe.denoiser.parameters())
        default_sampler = type(pipe.scheduler).__name__

        for s in songs:
            s["audio"], s["lrc"] = s["dir"] / "audio.wav", s["dir"] / "lyrics.lrc"
            y, sr = load_audio(s["audio"])
            s["audio_seconds"] = y.shape[-1] / sr
            s["frames"] = int(np.floor(s["audio_seconds"] * FPS + 1e-6))
            s["beat_col"] = music_features_at(y, sr, 0.0, s["frames"])[:, BEAT.start]
            # Warm-up: loads MiniLM, compiles librosa's kernels, sizes the allocator's pools.
            set_sampler(pipe, "ddim")
            t = time.perf_counter()
            pipe(str(s["audio"]), str(s["lrc"]), num_inference_steps=2 if args.quick else 10)
            if student is not None:
                student(str(s["audio"]), str(s["lrc"]))
            s["warmup_s"] = time.perf_counter() - t

            # Where the time goes besides the denoiser (default sampler's share), median of 3.
            parts: dict[str, list[float]] = {"load_audio_s": [], "music_features_s": [], "lyrics_s": []}
            enc = pipe.lyrics_encoder
            from justlmd.lmd_dataset.core.lyrics import read_lyrics

            lines = read_lyrics(s["lrc"])
            for _ in range(1 if args.quick else 3):
                t = time.perf_counter()
                y, sr = load_audio(s["audio"])
                parts["load_audio_s"].append(time.perf_counter() - t)
                t = time.perf_counter()
                music_features_at(
                    y, sr, 0.0, s["frames"], context=EXCERPT_CONTEXT_S, recipe=pipe.music_recipe
                )
                parts["music_features_s"].append(time.perf_counter() - t)
                enc.clear_cache()
                t = time.perf_counter()
                enc.frame_embeddings(lines, s["frames"], fps=FPS)
                parts["lyrics_s"].append(time.perf_counter() - t)
            s["breakdown"] = {k: statistics.median(v) for k, v in parts.items()}

        plan = []
        for s, (name, steps, gi, scales), threads in (
            (s, sm, th) for s in songs for sm in samplers for th in args.thread_counts
        ):
            if (
                name == "ddpm"
                and args.ddpm_max_seconds is not None
                and s["audio_seconds"] > args.ddpm_max_seconds
            ):
                continue
            runs = args.ddpm_repeats if name == "ddpm" else args.repeats
            plan.append(
                {
                    "song": s,
                    "name": name,
                    "steps": steps,
                    "guidance_interval": gi,
                    "scales": scales,
                    "threads": threads,
                    "runs": runs,
                    "times": [],
                    "cpu": [],
                    "den": [],
                    "calls": 0,
                    "q": [],
                }
            )
        competitor = _start_competitor() if args.busy else None
        for r in range(max(p["runs"] for p in plan)):
            for row in plan:
                if r >= row["runs"]:
                    continue
                s = row["song"]
                if row["name"] == "student":
                    p, tm, guidance = student, student_timer, {}  # guidance is in its weights
                else:
                    set_sampler(pipe, row["name"])
                    p, tm = pipe, timer
                    given = {"guidance_scale": args.guidance, "lyrics_guidance_scale": args.lyrics_guidance}
                    given.update(row["scales"])
                    guidance = {k: v for k, v in given.items() if v is not None}
                    if row["guidance_interval"] is not None:
                        guidance["guidance_start"], guidance["guidance_end"] = row["guidance_interval"]
                    # What the row samples with (the model's own defaults for what it leaves out).
                    row["settings"] = pipe.sampler_settings(row["steps"], **guidance)
                p.num_threads = row["threads"]
                row["threads_used"] = p.intra_op_threads() or torch.get_num_threads()
                p.lyrics_encoder.clear_cache()  # lyrics encoding is part of every run
                tm.reset()
                c0, t0 = _cpu_seconds(), time.perf_counter()
                out = p(
                    str(s["audio"]),
                    str(s["lrc"]),
                    num_inference_steps=row["steps"],
                    generator=torch.Generator().manual_seed(r),
                    **guidance,
                )
                row["times"].append(time.perf_counter() - t0)
                row["cpu"].append(_cpu_seconds() - c0)
                row["den"].append(tm.seconds)
                row["calls"] = tm.calls
                if quality:
                    row["q"].append(song_quality(out.joints[0], s["beat_col"], s["truth"]["lines"], 0.0))
                print(
                    f"  {s['name']} {row['name']}:{row['steps']} threads {row['threads']} "
                    f"run {r + 1}/{row['runs']}: "
                    f"{row['times'][-1]:.2f} s",
                    flush=True,
                )

        if competitor is not None:
            competitor.kill()
            competitor.wait()
        rows = []
        for row in plan:
            s = row["song"]
            med = statistics.median(row["times"])
            dance_s = s["frames"] / FPS
            rows.append(
                {
                    "song": s["name"],
                    "song_seconds": s["audio_seconds"],
                    "dance_seconds": dance_s,
                    "sampler": SAMPLER_NAMES[row["name"]]
                    + (f" ({type(student.scheduler).__name__})" if row["name"] == "student" else "")
                    + (f", guided {gi[0]:g}-{gi[1]:g}" if (gi := row["guidance_interval"]) else "")
                    + "".join(f", {k.split('_')[0]} {v:g}" for k, v in row["scales"].items())
                    + _own_label(row, pipe),
                    "guidance_interval": row["guidance_interval"],
                    "scales": row["scales"],
                    "settings": row.get("settings"),
                    "scheduler": row["name"],
                    "steps": row["steps"],
                    "threads": row["threads"],
                    "threads_used": row["threads_used"],
                    "busy": args.busy,
                    "runs": len(row["times"]),
                    "runs_s": [round(t, 3) for t in row["times"]],
                    "median_s": med,
                    "realtime_x": dance_s / med,
                    "cpu_s_median": statistics.median(row["cpu"]),
                    "denoiser_s_median": statistics.median(row["den"]),
                    "denoiser_calls_per_run": row["calls"],
                    "bas": _mean([q["bas"] for q in row["q"]]),
                    "pfc": _mean([q["pfc"] for q in row["q"]]),
                    "gesture_acc": _mean([q["gesture_acc"] for q in row["q"]]),
                }
            )
        ground_truth = []
        for s in songs:
            j = s["gt_motion"].joints()
            t0 = float(s["truth"]["t0"])
            y, sr = load_audio(s["audio"])
            beat_col = music_features_at(y, sr, t0, j.shape[0])[:, BEAT.start]
            ground_truth.append(
                {
                    "song": s["name"],
                    "song_seconds": s["audio_seconds"],
                    **song_quality(j, beat_col, s["truth"]["lines"], t0),
                }
            )
        song_facts = [
            {
                "name": s["name"],
                "synth_seed": s["seed"],
                "requested_seconds": s["requested_seconds"],
                "audio_seconds": s["audio_seconds"],
                "frames": s["frames"],
                "tempo": s["truth"]["tempo"],
                "lyric_lines": len(s["truth"]["lines"]),
                "keyword_lines": sum(ln["gesture"] is not None for ln in s["truth"]["lines"]),
                "synth_s": s["synth_s"],
                "warmup_s": s["warmup_s"],
                "breakdown": s["breakdown"],
            }
            for s in songs
        ]

    target_row = next(
        (
            r
            for r in rows
            if r["scheduler"] == "ddim"
            and r["steps"] == 50
            and abs(r["song_seconds"] - 30) < 15
            and r["guidance_interval"] is None
            and not r["scales"]
        ),
        None,
    )
    target = {
        "description": "default sampler (DDIM 50, the model's own guidance) >= 10x real time on the 30 s song",
        "threshold_realtime_x": TARGET_REALTIME,
        "measured_realtime_x": target_row["realtime_x"] if target_row else None,
        "met": None if target_row is None else bool(target_row["realtime_x"] >= TARGET_REALTIME),
    }
    student_row = next(
        (r for r in rows if r["scheduler"] == "student" and abs(r["song_seconds"] - 30) < 15
         and r["steps"] == (student.sampler_settings()["num_inference_steps"] if student else -1)),
        None,
    )  # fmt: skip
    student_target = {
        "description": "distilled student, its default steps, >= 50x real time on the 30 s song end to end",
        "threshold_realtime_x": TARGET_STUDENT_REALTIME,
        "measured_realtime_x": student_row["realtime_x"] if student_row else None,
        "met": None if student_row is None else bool(student_row["realtime_x"] >= TARGET_STUDENT_REALTIME),
    }
    result = {
        "benchmark": "generate",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "quick": args.quick,
        "machine": probe.info(torch=torch.__version__, torch_threads=torch.get_num_threads()),
        "model": {
            "source": source,
            "random_weights": args.random_weights,
            "denoiser_parameters": n_params,
            "denoiser_config": {k: v for k, v in pipe.denoiser.config.items() if not k.startswith("_")},
            "saved_scheduler": default_sampler,
        },
        "settings": {
            "busy": args.busy,
            "threads": args.thread_counts,
            "guidance_scale": args.guidance,  # None: each row's own, else the model's
            "lyrics_guidance_scale": args.lyrics_guidance,
            "model_sampler_defaults": pipe.sampler_defaults,
            "repeats": args.repeats,
            "ddpm_repeats": args.ddpm_repeats,
            "ddpm_max_seconds": args.ddpm_max_seconds,
            "synth_seed": args.seed,
            "timing": "wall clock of pipe(audio path, LRC path) incl. audio decode, music features, "
            "lyrics encoding (cache cleared), sampling, decode + FK; model load excluded (warm-up run)",
            "quality": "BAS (music beats = BEAT column, Bailando direction, sigma^2=9) and PFC per 5 s "
            "segment; lyric-gesture accuracy per song; mean over the timed runs' dances (seeds 0..runs-1)",
        },
        "songs": song_facts,
        "rows": rows,
        "ground_truth": ground_truth,
        "target": target,
        "student": None if student is None else {"source": str(args.student), **student.distillation},
        "student_target": student_target,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from justlmd.lmd_dataset.core.io_utils import atomic_path

    with atomic_path(args.out) as tmp_json:
        tmp_json.write_text(json.dumps(result, indent=2, default=str) + "\n")

    print(f"\nGeneration benchmark ({source}; {torch.get_num_threads()} threads)\n")
    print(markdown_table(result))
    for f_ in song_facts:
        b = f_["breakdown"]
        print(
            f"{f_['name']}: {f_['audio_seconds']:.1f} s audio; load {b['load_audio_s']:.2f} s, music features "
            f"{b['music_features_s']:.2f} s, lyrics encoding {b['lyrics_s']:.2f} s per run"
        )
    if target["measured_realtime_x"] is not None:
        print(
            f"target: DDIM 50 on the 30 s song >= {TARGET_REALTIME:.0f}x real time: measured "
            f"{target['measured_realtime_x']:.2f}x -> {'met' if target['met'] else 'MISSED'}"
        )
    if student_target["measured_realtime_x"] is not None:
        print(
            f"target: distilled student on the 30 s song >= {TARGET_STUDENT_REALTIME:.0f}x real time: measured "
            f"{student_target['measured_realtime_x']:.2f}x -> {'met' if student_target['met'] else 'MISSED'}"
        )
    print(f"{probe.summary()}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
