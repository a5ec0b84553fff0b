"""Benchmark: seconds to render a dance video (MP4, H.264 + AAC) with music and lyric captions.

Renders ``--seconds`` (default 30) of a motion at 640x480 through ``pipelines.export.video`` and
reports wall time, frames per second and the realtime factor (video seconds per wall second), for
the full render+encode+mux and for drawing alone. The motion is a smooth procedural dance, or
``--motion`` (an .npz / smplfull.json / .bvh; looped or cut to the length). Results go to
``benchmarks/results/render.json``.

    python benchmarks/bench_render.py            # 30 s, 640x480
    python benchmarks/bench_render.py --motion ../shared/justlmd_sample/.../smplfull.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from lmd_dataset.io_utils import atomic_path  # noqa: E402
from lmd_dataset.lyrics import LyricLine  # noqa: E402
from lmd_dataset.motion import Motion  # noqa: E402
from lmd_dataset.skeleton import NUM_JOINTS  # noqa: E402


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


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (ffmpeg): robust to other users' load."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _load_motion(path: str, num_frames: int) -> Motion:
    from pipelines.export.cli import load_motion

    m = load_motion(path)
    if m.num_frames >= num_frames:
        return m.slice(0, num_frames)
    reps = -(-num_frames // m.num_frames)
    return Motion(np.tile(m.poses, (reps, 1))[:num_frames], np.tile(m.trans, (reps, 1))[:num_frames], m.fps)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="video length (default 30)")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--repeats", type=int, default=1, help="timed runs per case (the median is reported)")
    parser.add_argument(
        "--styles", default="stick,mannequin", help="comma-separated styles to time (default: both)"
    )
    parser.add_argument(
        "--motion", default=None, help="motion file to render instead of the procedural dance"
    )
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "render.json"))
    parser.add_argument("--keep", default=None, help="also keep the rendered MP4 here")
    args = parser.parse_args(argv)

    from pipelines.export.video import render_frames, render_video

    fps = 30.0
    frames = int(round(args.seconds * fps))
    motion = _load_motion(args.motion, frames) if args.motion else procedural_dance(frames, fps)
    audio = click_track(frames / fps + 1.0)
    lyrics = [
        LyricLine(f"line {i + 1}: we keep on dancing through the night", 0.5 + 3 * i, 3.0 + 3 * i)
        for i in range(int(args.seconds // 3))
    ]
    load = os.getloadavg()

    results = []
    with tempfile.TemporaryDirectory(prefix="bench-render-") as tmp:
        out_mp4 = Path(tmp) / "bench.mp4"
        cases = {}
        for style in [x.strip() for x in args.styles.split(",") if x.strip()]:
            cases[f"{style}: render + encode + mux (h264+aac)"] = lambda style=style: render_video(
                out_mp4, motion, audio=audio, lyrics=lyrics, width=args.width, height=args.height, style=style
            )
            cases[f"{style}: draw only (no encoding)"] = lambda style=style: sum(
                1
                for _ in render_frames(
                    motion, lyrics=lyrics, width=args.width, height=args.height, style=style
                )
            )
        for name, fn in cases.items():
            times, cpu = [], []
            for _ in range(args.repeats):
                c0 = _cpu_seconds()
                t0 = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t0)
                cpu.append(_cpu_seconds() - c0)
            sec = statistics.median(times)
            results.append(
                {
                    "case": name,
                    "frames": frames,
                    "video_seconds": frames / fps,
                    "wall_seconds": round(sec, 3),
                    "frames_per_second": round(frames / sec, 1),
                    "realtime_factor": round(frames / fps / sec, 2),
                    "cpu_seconds": round(statistics.median(cpu), 3),
                    "runs": [round(t, 3) for t in times],
                }
            )
        if args.keep:
            Path(args.keep).write_bytes(out_mp4.read_bytes())
        probe = subprocess.run(
            ["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
             "stream=nb_read_frames", "-of", "csv=p=0", str(out_mp4)],
            capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip

    ffmpeg_version = subprocess.run(
        ["ffmpeg", "-version"], capture_output=True, text=True
    ).stdout.splitlines()[0]
    print(f"\nRender benchmark: {frames} frames ({frames / fps:.0f} s) at {args.width}x{args.height}, "
          f"{os.cpu_count()} cores, load average {load[0]:.2f} at start\n")  # fmt: skip
    print(f"| {'case':44s} | {'seconds':>8s} | {'frames/s':>8s} | {'realtime x':>10s} | {'cpu s':>7s} |")
    print(f"|{'-' * 46}|{'-' * 10}|{'-' * 10}|{'-' * 12}|{'-' * 9}|")
    for r in results:
        print(
            f"| {r['case']:44s} | {r['wall_seconds']:8.2f} | {r['frames_per_second']:8.1f} "
            f"| {r['realtime_factor']:10.2f} | {r['cpu_seconds']:7.2f} |"
        )
    print(
        "(seconds = wall clock; cpu s = CPU time of Python + ffmpeg, which other users' load inflates less)"
    )
    print(f"\nframes in the mp4 (ffprobe): {probe}; target: <= 30 s for 30 s of video")
    report = {
        "benchmark": "render_video",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "motion": args.motion or "procedural dance",
        "width": args.width,
        "height": args.height,
        "fps": fps,
        "frames_in_mp4": int(probe),
        "machine": {
            "cpu_count": os.cpu_count(),
            "load_average_at_start": [round(x, 2) for x in load],
            "platform": platform.platform(),
            "python": platform.python_version(),
            "ffmpeg": ffmpeg_version,
        },
        "results": results,
    }
    out = Path(args.out)
    with atomic_path(out) as tmp_json:
        tmp_json.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
