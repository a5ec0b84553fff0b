"""Benchmark: seconds to render a dance video (MP4, H.264 + AAC), today's renderer beside the PIL one.

Renders ``--seconds`` (default 30; ``--quick``: 10) of a motion at 640x480 through
``justlmd.pipelines.export.video`` and, in the same run, through the PIL renderer it replaced (the
``video.py`` of commit ``--baseline-rev``, read from git into a temporary module; skipped with a
note when git or that commit is missing, or with ``--no-baseline``). For each style it reports
wall time, CPU time (Python + ffmpeg), frames per second and the realtime factor (video seconds
per wall second) for the full render + encode + mux and for drawing alone, and the ratios
baseline / new. The picture check compares the two renderers' frames (every 10th frame: mean and
99th percentile of |difference| on 0-255 levels) and each MP4 against its own frames (PSNR, dB),
beside the file sizes. The motion is a smooth procedural dance (or ``--motion``, looped or cut);
the song is a 120 BPM click track over a chord (or ``--audio``, a recording cut to the length).
Results go to ``benchmarks/results/render.json``.

    python benchmarks/bench_render.py                # 30 s, 640x480, both styles
    python benchmarks/bench_render.py --quick        # 10 s
    python benchmarks/bench_render.py --audio data/music/train/some_song.ogg
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
import time
import types
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from _machine import MachineProbe, cpu_seconds  # noqa: E402

from justlmd.lmd_dataset.core.io_utils import atomic_path  # noqa: E402
from justlmd.lmd_dataset.core.lyrics import LyricLine  # noqa: E402
from justlmd.lmd_dataset.core.motion import Motion  # noqa: E402
from justlmd.lmd_dataset.core.skeleton import NUM_JOINTS  # noqa: E402

#: The last commit whose pipelines/export/video.py drew with PIL (the baseline).
BASELINE_REV = "fef435d"


def procedural_dance(num_frames: int, fps: float = 30.0, seed: int = 0) -> Motion:
    """A smooth dance-like motion: bouncing knees, swinging arms, a slowly turning, drifting root."""
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames) / fps
    beat = 2 * np.pi * 2.0 * t  # 120 bpm
    poses = np.zeros((num_frames, NUM_JOINTS, 3))
    poses[:, 0, 1] = 0.8 * np.sin(2 * np.pi * t / 12)
    for hip, knee, sign in ((1, 4, 1.0), (2, 5, -1.0)):
        poses[:, hip, 0] = -0.35 * np.maximum(0, sign * np.sin(beat / 2))
        poses[:, knee, 0] = 0.7 * np.maximum(0, sign * np.sin(beat / 2))
    poses[:, 16, 2] = -1.0 + 0.8 * np.sin(beat / 2)
    poses[:, 17, 2] = 1.0 + 0.8 * np.sin(beat / 2 + 1.3)
    poses[:, 18, 1] = -0.9 * (1 + np.sin(beat)) / 2
    poses[:, 19, 1] = 0.9 * (1 + np.cos(beat)) / 2
    poses[:, 3, 2] = 0.15 * np.sin(beat / 4)
    poses += 0.05 * np.sin(beat[:, None, None] / 3 + rng.uniform(0, 6.3, (NUM_JOINTS, 3)))
    trans = np.stack(
        [0.7 * np.sin(2 * np.pi * t / 10), 0.92 + 0.03 * np.cos(beat), 0.5 * np.sin(2 * np.pi * t / 7)], -1
    )
    return Motion(poses=poses.reshape(num_frames, 72), trans=trans, fps=fps)


def click_track(seconds: float, sr: int = 44100) -> tuple[np.ndarray, int]:
    """Stereo 120 bpm clicks over a quiet chord, as (samples (N, 2), sr)."""
    t = np.arange(int(seconds * sr)) / sr
    chord = sum(0.05 * np.sin(2 * np.pi * f * t) for f in (220.0, 277.2, 329.6))
    clicks = 0.4 * np.exp(-((t % 0.5) * 60.0)) * np.sin(2 * np.pi * 1000 * t)
    mono = (chord + clicks).astype(np.float32)
    return np.stack([mono, mono], -1), sr


def recording(path: str, seconds: float) -> tuple[np.ndarray, int]:
    """``seconds`` of a recording (from its middle when longer, looped when shorter), (N, C), sr."""
    from justlmd.lmd_dataset.core.music import load_audio

    y, sr = load_audio(path, sr=None, mono=False)
    y = np.asarray(y, np.float32)
    y = y.T if y.ndim == 2 and y.shape[0] < y.shape[1] else y.reshape(len(y), -1)
    n = int(seconds * sr)
    if len(y) >= n:
        start = (len(y) - n) // 2
        return np.ascontiguousarray(y[start : start + n]), sr
    return np.ascontiguousarray(np.tile(y, (-(-n // len(y)), 1))[:n]), sr


def _load_motion(path: str, num_frames: int) -> Motion:
    from justlmd.pipelines.export.cli import load_motion

    m = load_motion(path)
    if m.num_frames >= num_frames:
        return m.slice(0, num_frames)
    reps = -(-num_frames // m.num_frames)
    return Motion(np.tile(m.poses, (reps, 1))[:num_frames], np.tile(m.trans, (reps, 1))[:num_frames], m.fps)


def baseline_module(rev: str) -> types.ModuleType | None:
    """``pipelines/export/video.py`` of commit ``rev`` as a module (relative imports made absolute)."""
    try:
        src = subprocess.run(
            ["git", "-C", str(REPO), "show", f"{rev}:pipelines/export/video.py"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    src = src.replace("from ._", "from justlmd.pipelines.export._")
    mod = types.ModuleType(f"video_{rev}")
    mod.__file__ = f"<git {rev}:pipelines/export/video.py>"
    sys.modules[mod.__name__] = mod  # dataclasses look their module up
    exec(compile(src, mod.__file__, "exec"), mod.__dict__)
    return mod


def _psnr(mp4: Path, frames_rgb: Path, width: int, height: int, fps: float) -> float:
    """Mean PSNR (dB) of the MP4's frames against raw RGB frames (ffmpeg's psnr filter)."""
    err = subprocess.run(
        ["ffmpeg", "-hide_banner", "-i", str(mp4), "-f", "rawvideo", "-pix_fmt", "rgb24",
         "-s", f"{width}x{height}", "-framerate", f"{fps:g}", "-i", str(frames_rgb),
         "-lavfi", "[0:v][1:v]psnr", "-f", "null", "-"],
        capture_output=True, text=True,
    ).stderr  # fmt: skip
    m = re.search(r"average:([\d.]+|inf)", err)
    return float(m.group(1)) if m else float("nan")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="video length (default 30)")
    parser.add_argument("--quick", action="store_true", help="10 s of video")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--repeats", type=int, default=1, help="timed runs per case (the median is reported)")
    parser.add_argument(
        "--styles", default="stick,mannequin", help="comma-separated styles to time (default: both)"
    )
    parser.add_argument(
        "--motion", default=None, help="motion file to render instead of the procedural dance"
    )
    parser.add_argument("--audio", default=None, help="recording to use instead of the click track")
    parser.add_argument("--baseline-rev", default=BASELINE_REV, help="git commit of the PIL renderer")
    parser.add_argument("--no-baseline", action="store_true", help="time today's renderer only")
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "render.json"))
    parser.add_argument("--keep", default=None, help="also keep the last rendered MP4 here")
    args = parser.parse_args(argv)
    if args.quick:
        args.seconds = 10.0

    from justlmd.pipelines.export import video

    fps = 30.0
    frames = int(round(args.seconds * fps))
    motion = _load_motion(args.motion, frames) if args.motion else procedural_dance(frames, fps)
    audio = recording(args.audio, frames / fps + 1.0) if args.audio else click_track(frames / fps + 1.0)
    lyrics = [
        LyricLine(f"line {i + 1}: we keep on dancing through the night", 0.5 + 3 * i, 3.0 + 3 * i)
        for i in range(int(args.seconds // 3))
    ]
    styles = [x.strip() for x in args.styles.split(",") if x.strip()]
    kw = dict(lyrics=lyrics, width=args.width, height=args.height)
    old = None if args.no_baseline else baseline_module(args.baseline_rev)
    baseline_note = (
        "not run (--no-baseline)"
        if args.no_baseline
        else f"commit {args.baseline_rev}"
        if old
        else f"not found (git show {args.baseline_rev}:pipelines/export/video.py failed)"
    )
    probe = MachineProbe()

    # first use compiles the rasteriser (cached afterwards): timed apart, outside the cases
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-render-warm-") as tmp:
        for style in styles:
            video.render_video(
                Path(tmp) / "w.mp4",
                procedural_dance(3),
                audio=click_track(1.0),
                width=64,
                height=48,
                style=style,
            )
    warm_up = time.perf_counter() - t0

    results, picture = [], {}
    with tempfile.TemporaryDirectory(prefix="bench-render-") as tmp:
        tmp = Path(tmp)
        for style in styles:
            impls = [("new", video)] + ([("baseline", old)] if old else [])
            for label, mod in impls:
                mp4 = tmp / f"{style}_{label}.mp4"
                cases = {
                    "render + encode + mux": lambda mod=mod, mp4=mp4, style=style: mod.render_video(
                        mp4, motion, audio=audio, style=style, **kw
                    ),
                    "draw only": lambda mod=mod, style=style: sum(
                        1 for _ in mod.render_frames(motion, style=style, **kw)
                    ),
                }
                for case, fn in cases.items():
                    times, cpu = [], []
                    for _ in range(args.repeats):
                        c0 = cpu_seconds(children=True)
                        t = time.perf_counter()
                        fn()
                        times.append(time.perf_counter() - t)
                        cpu.append(cpu_seconds(children=True) - c0)
                    sec = statistics.median(times)
                    results.append(
                        {
                            "style": style,
                            "renderer": label,
                            "case": case,
                            "frames": frames,
                            "video_seconds": frames / fps,
                            "wall_seconds": round(sec, 3),
                            "frames_per_second": round(frames / sec, 1),
                            "realtime_factor": round(frames / fps / sec, 2),
                            "cpu_seconds": round(statistics.median(cpu), 3),
                            "runs": [round(t, 3) for t in times],
                        }
                    )
                # the MP4 against the frames it encodes
                raw = tmp / f"{style}_{label}.rgb"
                with open(raw, "wb") as fh:
                    for fr in mod.render_frames(motion, style=style, **kw):
                        fh.write(np.asarray(fr, np.uint8).tobytes())
                picture.setdefault(style, {})[label] = {
                    "mp4_kb": round(mp4.stat().st_size / 1e3),
                    "psnr_db_vs_own_frames": round(_psnr(mp4, raw, args.width, args.height, fps), 2),
                }
                if args.keep:
                    Path(args.keep).write_bytes(mp4.read_bytes())
            if old:
                a = np.fromfile(tmp / f"{style}_new.rgb", np.uint8).reshape(-1, args.height, args.width, 3)
                b = np.fromfile(tmp / f"{style}_baseline.rgb", np.uint8).reshape(a.shape)
                d = np.abs(a[::10].astype(np.int16) - b[::10])
                picture[style]["frames_new_vs_baseline"] = {
                    "mean_abs_levels": round(float(d.mean()), 4),
                    "p99_abs_levels": float(np.percentile(d, 99)),
                    "share_of_pixels_differing": round(float((d.max(-1) > 0).mean()), 5),
                }
            probe_mp4 = tmp / f"{style}_new.mp4"
            nb = subprocess.run(
                ["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
                 "stream=nb_read_frames", "-of", "csv=p=0", str(probe_mp4)],
                capture_output=True, text=True, check=True,
            ).stdout.strip()  # fmt: skip
            picture[style]["frames_in_new_mp4"] = int(nb)

    def row(style: str, label: str, case: str) -> dict | None:
        return next(
            (r for r in results if (r["style"], r["renderer"], r["case"]) == (style, label, case)), None
        )

    ratios = {}
    for style in styles:
        for case in ("render + encode + mux", "draw only"):
            n, b = row(style, "new", case), row(style, "baseline", case)
            if n and b:
                ratios[f"{style}: {case}"] = {
                    "wall": round(b["wall_seconds"] / n["wall_seconds"], 2),
                    "cpu": round(b["cpu_seconds"] / n["cpu_seconds"], 2),
                }

    ffmpeg_version = subprocess.run(
        ["ffmpeg", "-version"], capture_output=True, text=True
    ).stdout.splitlines()[0]
    machine = probe.info(ffmpeg=ffmpeg_version)
    print(
        f"\nRender benchmark: {frames} frames ({frames / fps:.0f} s) at {args.width}x{args.height}, "
        f"audio {'from ' + args.audio if args.audio else 'click track'}; baseline (PIL renderer) {baseline_note}\n"
    )
    print(f"| {'style: case':38s} | {'renderer':8s} | {'seconds':>8s} | {'frames/s':>8s} | {'realtime x':>10s} | {'cpu s':>7s} | {'baseline/new':>12s} |")  # fmt: skip
    print(f"|{'-' * 40}|{'-' * 10}|{'-' * 10}|{'-' * 10}|{'-' * 12}|{'-' * 9}|{'-' * 14}|")
    for r in results:
        key = f"{r['style']}: {r['case']}"
        ratio = ratios.get(key) if r["renderer"] == "new" else None
        rt = f"{ratio['wall']:.2f}x" if ratio else ""
        print(
            f"| {key:38s} | {r['renderer']:8s} | {r['wall_seconds']:8.2f} | {r['frames_per_second']:8.1f} "
            f"| {r['realtime_factor']:10.2f} | {r['cpu_seconds']:7.2f} | {rt:>12s} |"
        )
    print(
        "(seconds = wall clock; cpu s = CPU time of Python + ffmpeg, which other users' load inflates less; "
        "baseline/new = wall-clock speed-up)"
    )
    if ratios:
        print("speed-up, CPU time: " + ", ".join(f"{k} {v['cpu']:.2f}x" for k, v in ratios.items()))
    print(f"first use compiled the rasteriser in {warm_up:.1f} s (cached afterwards; not in the cases)")
    print("\nPicture:")
    for style, p in picture.items():
        parts = [f"{label}: {v['mp4_kb']} kB, PSNR {v['psnr_db_vs_own_frames']:.2f} dB vs its frames"
                 for label, v in p.items() if isinstance(v, dict) and "mp4_kb" in v]  # fmt: skip
        fd = p.get("frames_new_vs_baseline")
        if fd:
            parts.append(
                f"frames new vs baseline: mean |d| {fd['mean_abs_levels']:.4f}, 99th pct {fd['p99_abs_levels']:.1f} "
                f"levels, {fd['share_of_pixels_differing']:.3%} of pixels differ"
            )
        print(f"  {style}: " + "; ".join(parts) + f"; {p['frames_in_new_mp4']} frames in the MP4")
    print(probe.summary())
    report = {
        "benchmark": "render_video",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "motion": args.motion or "procedural dance",
        "audio": args.audio or "click track",
        "width": args.width,
        "height": args.height,
        "fps": fps,
        "baseline": baseline_note,
        "warm_up_seconds": round(warm_up, 2),
        "machine": machine,
        "results": results,
        "ratios_baseline_over_new": ratios,
        "picture": picture,
    }
    out = Path(args.out)
    with atomic_path(out) as tmp_json:
        tmp_json.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
