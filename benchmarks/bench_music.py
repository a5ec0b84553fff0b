"""Benchmark: the 35-d music features (``justlmd.lmd_dataset.core.music.music_features``) of a 3-minute song.

The song is an LMD-Synth song (``justlmd.lmd_dataset.synth``, seed 90212 by default, rendered in a
temporary folder), or ``--audio FILE``. Three figures, each from fresh subprocesses:

* ``cold``: the first call in a fresh process with an EMPTY ``NUMBA_CACHE_DIR``: importing
  librosa and compiling its numba kernels are included (what a first-time user waits);
* ``cold, numba cache warm``: the first call in a fresh process whose numba cache was filled by
  an earlier process (every later ``justlmd`` command: the default cache is
  ``~/.cache/justlmd/numba``);
* ``warm``: the median of ``--repeats`` further calls in the same process.

Each cold figure is split into the import (``justlmd.lmd_dataset.core.music`` + librosa) and the first call;
``load_audio`` (decode + mono) is timed separately. Results go to ``benchmarks/results/music.json``.

    python benchmarks/bench_music.py
    python benchmarks/bench_music.py --quick           # a 20 s song, one cold run
    python benchmarks/bench_music.py --audio song.mp3
"""

from __future__ import annotations

import argparse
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

# Run in a fresh interpreter: measures one cold start. Prints one JSON line.
_WORKER = r"""
import json, sys, time
t0 = time.perf_counter()
from justlmd.lmd_dataset import music
import librosa  # noqa: F401  (imported by the first call anyway; timed with the import)
t1 = time.perf_counter()
y, sr = music.load_audio(sys.argv[1])
t2 = time.perf_counter()
feats = music.music_features(y, sr)
t3 = time.perf_counter()
warm = []
for _ in range(int(sys.argv[2])):
    t = time.perf_counter()
    music.music_features(y, sr)
    warm.append(time.perf_counter() - t)
print(json.dumps({"import_s": t1 - t0, "load_audio_s": t2 - t1, "first_call_s": t3 - t2,
                  "warm_s": warm, "frames": int(feats.shape[0]), "audio_seconds": y.shape[-1] / sr, "sr": sr}))
"""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    p.add_argument("--audio", type=Path, default=None, help="audio file to use instead of a synth song")
    p.add_argument("--seconds", type=float, default=180.0, help="synth song length (default 180)")
    p.add_argument("--seed", type=int, default=90212, help="synth seed (default 90212)")
    p.add_argument("--cold-repeats", type=int, default=2, help="fresh processes per cold figure (median)")
    p.add_argument("--repeats", type=int, default=3, help="warm calls per process (median of all)")
    p.add_argument("--threads", type=int, default=2, help="OMP/BLAS threads of the worker (default 2)")
    p.add_argument("--quick", action="store_true", help="20 s song, one cold run, 2 warm calls")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "music.json")
    args = p.parse_args(argv)
    if args.quick:
        args.seconds, args.cold_repeats, args.repeats = 20.0, 1, 2
    return args


def run_worker(audio: Path, numba_dir: Path, warm_calls: int, threads: int) -> dict:
    env = {
        **os.environ,
        "NUMBA_CACHE_DIR": str(numba_dir),
        "OMP_NUM_THREADS": str(threads),
        "OPENBLAS_NUM_THREADS": str(threads),
        "MKL_NUM_THREADS": str(threads),
        "PYTHONPATH": str(REPO),
    }
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", _WORKER, str(audio), str(warm_calls)],
        capture_output=True,
        text=True,
        env=env,
        timeout=1200,
    )
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"music worker failed:\n{proc.stderr[-3000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["process_wall_s"] = wall
    return out


def markdown_table(result: dict) -> str:
    a = result["audio_seconds"]
    out = [
        "| case | import s | first call s | total s | realtime x (call) |",
        "|---|---:|---:|---:|---:|",
    ]
    for key, label in (("cold", "cold (empty numba cache)"), ("cold_numba_cached", "cold, numba cache warm")):
        c = result[key]
        out.append(
            f"| {label} | {c['import_s']:.2f} | {c['first_call_s']:.2f} | {c['import_s'] + c['first_call_s']:.2f} "
            f"| {a / c['first_call_s']:.0f} |"
        )
    w = result["warm_s"]
    out.append(f"| warm (median of {result['warm_calls']}) | - | {w:.2f} | {w:.2f} | {a / w:.0f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    probe = MachineProbe()  # load average and CPU ticks at the start
    with tempfile.TemporaryDirectory(prefix="justlmd-bench-music-") as tmp:
        tmp = Path(tmp)
        if args.audio is not None:
            if not args.audio.is_file():
                print(f"bench_music: {args.audio} not found", file=sys.stderr)
                return 2
            audio, source = args.audio, str(args.audio)
        else:
            from justlmd.lmd_dataset.synth.generate import generate_song

            generate_song(tmp / "song", seed=args.seed, duration_s=args.seconds)
            audio = tmp / "song" / "audio.wav"
            source = f"LMD-Synth song, seed {args.seed}, {args.seconds:g} s requested (synthetic)"
        cold, cached = [], []
        for r in range(args.cold_repeats):
            numba_dir = tmp / f"numba{r}"  # empty: this process compiles librosa's kernels
            cold.append(run_worker(audio, numba_dir, args.repeats, args.threads))
            cached.append(run_worker(audio, numba_dir, args.repeats, args.threads))
            print(
                f"  round {r + 1}: cold first call {cold[-1]['first_call_s']:.2f} s, "
                f"cached-numba first call {cached[-1]['first_call_s']:.2f} s",
                flush=True,
            )

    def med(rows: list[dict], key: str) -> float:
        return statistics.median(r[key] for r in rows)

    warm_all = [w for r in cold + cached for w in r["warm_s"]]
    result = {
        "benchmark": "music",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "quick": args.quick,
        "audio": source,
        "audio_seconds": cold[0]["audio_seconds"],
        "sample_rate": cold[0]["sr"],
        "frames": cold[0]["frames"],
        "machine": probe.info(threads=args.threads),
        "cold": {k: med(cold, k) for k in ("import_s", "load_audio_s", "first_call_s", "process_wall_s")},
        "cold_numba_cached": {
            k: med(cached, k) for k in ("import_s", "load_audio_s", "first_call_s", "process_wall_s")
        },
        "warm_s": statistics.median(warm_all),
        "warm_calls": len(warm_all),
        "cold_runs": cold,
        "cold_numba_cached_runs": cached,
    }
    from justlmd.lmd_dataset.core.io_utils import atomic_path

    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as f:
        f.write_text(json.dumps(result, indent=2) + "\n")
    print(
        f"\nMusic features, {result['audio_seconds']:.1f} s of audio ({source}); "
        f"load_audio {result['cold']['load_audio_s']:.2f} s\n"
    )
    print(markdown_table(result))
    print(f"{probe.summary()}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
