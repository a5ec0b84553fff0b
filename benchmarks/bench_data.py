"""Benchmark: building the JustLMD builder configs and loading the exported Parquet.

Copies the real sample's motion songs (``../shared/justlmd_sample``, full length) into a temporary
raw folder. The sample has no audio (not redistributable), so each song gets a **STAND-IN**
``audio.wav`` in the release's format (stereo, 18 kHz, 16-bit): a generated tone and click track
as long as the song's lyrics need. Decoding, resampling and the music features cost the same
per second of audio whatever it contains; beat tracking may differ a little on real music.

Reports, in seconds per minute of motion:

- ``cold``: the first build of the config in this process (fresh ``datasets`` cache; for
  ``clips`` this includes importing librosa and, unless ``--keep-numba-cache``, compiling its
  numba kernels into an empty cache);
- ``warm``: median of ``--repeats`` rebuilds (fresh ``datasets`` cache each time);
- ``cached``: reopening the already built ``datasets`` cache.

and rows/s of ``datasets.load_dataset`` on the Hub export (Parquet): the first load (Parquet ->
Arrow cache) plus a full pass, full passes in the python and numpy formats, and streaming.
Results go to ``benchmarks/results/data.json``.

    python benchmarks/bench_data.py
    python benchmarks/bench_data.py --repeats 5 --stride-frames 15
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
from _machine import MachineProbe  # noqa: E402  (benchmarks/ is on sys.path: the script's folder)

SAMPLE = REPO.parent / "shared" / "justlmd_sample"
AUDIO_NOTE = (
    "STAND-IN audio: generated tone + click track (stereo, 18 kHz, 16-bit) in place of the songs' "
    "audio, which the sample does not include"
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    p.add_argument("--sample", type=Path, default=SAMPLE, help=f"the JustLMD sample (default {SAMPLE})")
    p.add_argument("--repeats", type=int, default=3, help="warm builds and load passes to take the median of")
    p.add_argument("--stride-frames", type=int, default=15, help="clips stride in frames (default 15)")
    p.add_argument("--clip-frames", type=int, default=150, help="clips length in frames (default 150)")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "data.json")
    p.add_argument(
        "--keep-numba-cache",
        action="store_true",
        help="use the persistent numba cache (cold then excludes librosa's JIT compile)",
    )
    return p.parse_args(argv)


def make_raw(sample: Path, dst: Path) -> dict[str, dict]:
    """Copy the sample's motion songs with STAND-IN audio; returns per-song facts."""
    import numpy as np
    import soundfile as sf

    from justlmd.lmd_dataset.core.lyrics import read_lyrics

    facts = {}
    motions = sorted(sample.glob("Songs_*/*/smplfull.json")) + sorted(
        sample.glob("Songs_*/*/output-smpl-3d/smplfull.json")
    )
    if not motions:
        raise SystemExit(f"no smplfull.json under {sample}: pass --sample")
    for k, motion in enumerate(motions):
        src = motion.parent if motion.parent.name != "output-smpl-3d" else motion.parent.parent
        song = dst / src.parent.name / src.name
        song.mkdir(parents=True)
        for name in ("lyrics.lrc", "sliced.json"):
            shutil.copy(src / name, song / name)
        shutil.copy(motion, song / "smplfull.json")
        frames = len(json.loads(motion.read_text()))
        lines = read_lyrics(song / "lyrics.lrc")
        seconds = max(max(ln.start for ln in lines), lines[0].start + frames / 30) + 2.0
        sr = 18000
        t = np.arange(int(seconds * sr)) / sr
        y = 0.15 * np.sin(2 * np.pi * (196 + 30 * k) * t) + 0.01 * np.random.default_rng(k).standard_normal(
            t.size
        )
        y[(t % 0.5) < 0.01] += 0.5  # 120 BPM clicks
        sf.write(str(song / "audio.wav"), np.stack([y, 0.8 * y], 1).astype(np.float32), sr, subtype="PCM_16")
        facts[src.name] = {"frames": frames, "audio_seconds": round(seconds, 3)}
    return facts


def build(raw: Path, config: str, cache: Path, force: bool = True, **kw):
    from justlmd.lmd_dataset.hub.builder import build_dataset

    t = time.perf_counter()
    dd = build_dataset(raw, config, cache_dir=cache, force=force, validation_fraction=0.0, **kw)
    return time.perf_counter() - t, dd


def passes(ds_factory, repeats: int) -> float:
    """Median rows/s of full passes over a (re)created dataset iterator."""
    rates = []
    for _ in range(repeats):
        ds = ds_factory()
        t = time.perf_counter()
        n = sum(1 for _ in ds)
        rates.append(n / (time.perf_counter() - t))
    return statistics.median(rates)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if not args.sample.is_dir():
        print(f"bench_data: the sample {args.sample} is not present (pass --sample)", file=sys.stderr)
        return 2
    # The machine may be shared: record its load so the figures can be read with it.
    probe = MachineProbe()
    work = Path(tempfile.mkdtemp(prefix="justlmd-bench-data-"))
    if not args.keep_numba_cache:
        # Before librosa/numba are imported: "cold" then includes compiling librosa's kernels.
        os.environ["NUMBA_CACHE_DIR"] = str(work / "numba")
    os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    t_import = time.perf_counter()
    import datasets

    datasets.disable_progress_bars()
    from justlmd.lmd_dataset.hub.export import export_to_hub_layout

    t_import = time.perf_counter() - t_import
    try:
        raw = work / "raw"
        facts = make_raw(args.sample, raw)
        minutes = sum(f["frames"] for f in facts.values()) / 30 / 60
        print(f"{len(facts)} songs, {minutes:.2f} min of motion ({AUDIO_NOTE})")
        clip_kw = {"clip_frames": args.clip_frames, "stride_frames": args.stride_frames}
        results: dict = {"build": {}, "load": {}}
        exports = {}
        for config in ("songs", "clips"):
            kw = clip_kw if config == "clips" else {}
            cold, dd = build(raw, config, work / f"cache-{config}-cold", **kw)
            warm = []
            for r in range(args.repeats):
                dt, dd = build(raw, config, work / f"cache-{config}-warm{r}", **kw)
                warm.append(dt)
            cached, dd = build(raw, config, work / f"cache-{config}-warm0", force=False, **kw)
            rows = sum(len(d) for d in dd.values())
            t = time.perf_counter()
            out = export_to_hub_layout(dd, work / f"hub-{config}", config, progress=False)
            export_s = time.perf_counter() - t
            exports[config] = (out, rows)
            results["build"][config] = {
                "rows": rows,
                "cold_s": cold,
                "warm_s_median": statistics.median(warm),
                "warm_s_all": warm,
                "cached_s": cached,
                "cold_s_per_motion_min": cold / minutes,
                "warm_s_per_motion_min": statistics.median(warm) / minutes,
                "cached_s_per_motion_min": cached / minutes,
                "export_s": export_s,
                "export_mb": sum(p.stat().st_size for p in (out / "data").iterdir()) / 1e6,
            }
        for config, (out, _rows) in exports.items():
            cache = work / f"load-cache-{config}"
            t = time.perf_counter()
            ds = datasets.load_dataset(str(out), split="train", cache_dir=str(cache))
            n = sum(1 for _ in ds)
            first = n / (time.perf_counter() - t)
            python = passes(lambda ds=ds: ds, args.repeats)
            numpy = passes(lambda ds=ds: ds.with_format("numpy"), args.repeats)
            stream = passes(
                lambda out=out: datasets.load_dataset(str(out), split="train", streaming=True), args.repeats
            )
            stream_np = passes(
                lambda out=out: datasets.load_dataset(str(out), split="train", streaming=True).with_format(
                    "numpy"
                ),
                args.repeats,
            )
            results["load"][config] = {
                "rows": n,
                "first_load_and_pass_rows_per_s": first,
                "python_rows_per_s": python,
                "numpy_rows_per_s": numpy,
                "streaming_rows_per_s": stream,
                "streaming_numpy_rows_per_s": stream_np,
            }
    finally:
        shutil.rmtree(work, ignore_errors=True)

    print()
    print(f"Build (seconds per minute of motion; {minutes:.2f} min, {AUDIO_NOTE})")
    print(f"{'config':<8} {'rows':>6} {'cold':>8} {'warm':>8} {'cached':>8} {'export s':>9} {'MB':>7}")
    for config, r in results["build"].items():
        print(
            f"{config:<8} {r['rows']:>6} {r['cold_s_per_motion_min']:>8.2f} {r['warm_s_per_motion_min']:>8.2f} "
            f"{r['cached_s_per_motion_min']:>8.3f} {r['export_s']:>9.2f} {r['export_mb']:>7.1f}"
        )
    print()
    print("load_dataset on the export (rows/s, train split)")
    print(
        f"{'config':<8} {'rows':>6} {'1st load+pass':>14} {'python':>9} {'numpy':>9} {'stream':>9} {'stream np':>10}"
    )
    for config, r in results["load"].items():
        print(
            f"{config:<8} {r['rows']:>6} {r['first_load_and_pass_rows_per_s']:>14.1f} {r['python_rows_per_s']:>9.1f} "
            f"{r['numpy_rows_per_s']:>9.1f} {r['streaming_rows_per_s']:>9.1f} {r['streaming_numpy_rows_per_s']:>10.1f}"
        )

    import datasets as ds_mod

    from justlmd.lmd_dataset.core.io_utils import atomic_path

    payload = {
        "benchmark": "data",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": probe.info(
            processor=platform.processor() or platform.machine(),
            datasets=ds_mod.__version__,
            omp_num_threads=os.environ.get("OMP_NUM_THREADS"),
        ),
        "audio": AUDIO_NOTE,
        "songs": facts,
        "motion_minutes": minutes,
        "clips": clip_kw,
        "repeats": args.repeats,
        "numba_cache": "persistent"
        if args.keep_numba_cache
        else "empty at start (cold includes JIT compile)",
        "import_s": t_import,
        **results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp:
        tmp.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"\n{probe.summary()}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
