"""``justlmd prepare``: build a JustLMD config from a raw download and export it to the Hub layout.

    justlmd prepare --raw /data/JustLMD --out /data/justlmd-clips --config clips

The build runs in a private, temporary ``datasets`` cache (so a rebuild never picks up stale
rows from an earlier run on edited raw files); the export is atomic (``--out`` is only created
when everything succeeded). Then ``datasets.load_dataset("/data/justlmd-clips")`` loads it.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

from .builder import (
    DEFAULT_CLIP_FRAMES,
    DEFAULT_SLICED_SECONDS,
    DEFAULT_STRIDE_FRAMES,
    DEFAULT_VALIDATION_FRACTION,
)

CONFIGS = ("songs", "clips", "sliced")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``justlmd prepare``."""
    parser.add_argument("--raw", required=True, type=Path, help="raw folder holding Songs_*/<song>/")
    parser.add_argument("--out", required=True, type=Path, help="output folder (Parquet shards + README.md)")
    parser.add_argument(
        "--config", choices=CONFIGS, default="songs", help="which config to build (default: songs)"
    )
    parser.add_argument(
        "--clip-frames",
        type=int,
        default=DEFAULT_CLIP_FRAMES,
        help=f"clips: window length in 30 fps frames (default {DEFAULT_CLIP_FRAMES} = 5 s)",
    )
    parser.add_argument(
        "--stride-frames",
        type=int,
        default=DEFAULT_STRIDE_FRAMES,
        help=f"clips: hop between windows in frames (default {DEFAULT_STRIDE_FRAMES} = 0.5 s)",
    )
    parser.add_argument(
        "--sliced-seconds",
        type=float,
        default=DEFAULT_SLICED_SECONDS,
        help=f"sliced: group window in seconds (default {DEFAULT_SLICED_SECONDS:g})",
    )
    parser.add_argument(
        "--validation-fraction",
        type=float,
        default=DEFAULT_VALIDATION_FRACTION,
        help="share of non-test songs in validation, chosen by a hash of the song id "
        f"(default {DEFAULT_VALIDATION_FRACTION:g}; 0 = no validation split)",
    )
    parser.add_argument(
        "--validation-songs",
        default=None,
        help="comma-separated song ids for validation (overrides --validation-fraction)",
    )
    parser.add_argument(
        "--skip-bad-songs",
        action="store_true",
        help="log a warning and skip a broken song folder instead of stopping",
    )
    parser.add_argument(
        "--no-clip-audio", action="store_true", help="clips/sliced: leave out the audio excerpt"
    )
    parser.add_argument(
        "--max-shard-size", default="500MB", help="largest Parquet shard, audio included (default 500MB)"
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace --out if it exists and is not empty"
    )


def run(args: argparse.Namespace) -> int:
    """Build, export and print a summary (rows per split). Errors are ValueError/FileNotFoundError."""
    import datasets

    from .builder import BadSongError, JustLMD
    from .hub_export import export_to_hub_layout

    raw: Path = args.raw.expanduser()
    out: Path = args.out.expanduser()
    if not raw.is_dir():
        raise FileNotFoundError(f"--raw {raw}: folder not found")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not args.overwrite:
        # Checked before the (long) build, not only by the atomic export at the end.
        raise FileExistsError(f"--out {out} exists and is not empty (pass --overwrite to replace it)")
    if out.resolve() == raw.resolve() or raw.resolve() in out.resolve().parents:
        raise ValueError(f"--out {out} must not be inside --raw {raw}")
    params: dict = {
        "validation_fraction": args.validation_fraction,
        "skip_bad_songs": bool(args.skip_bad_songs),
    }
    if args.validation_songs is not None:
        params["validation_songs"] = tuple(s.strip() for s in args.validation_songs.split(",") if s.strip())
    if args.config == "clips":
        params.update(clip_frames=args.clip_frames, stride_frames=args.stride_frames)
    if args.config == "sliced":
        params["sliced_seconds"] = args.sliced_seconds
    if args.config != "songs":
        params["clip_audio"] = not args.no_clip_audio

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="justlmd-prepare-") as cache:
        builder = JustLMD(config_name=args.config, data_dir=str(raw.resolve()), cache_dir=cache, **params)
        try:
            builder.download_and_prepare()
        except BadSongError as exc:
            if args.skip_bad_songs:
                raise
            raise ValueError(f"{exc} (pass --skip-bad-songs to skip bad songs and build the rest)") from None
        # A split whose songs were all skipped as bad is left out rather than exported empty.
        dd = datasets.DatasetDict({k: v for k, v in builder.as_dataset().items() if len(v)})
        if not dd:
            raise ValueError(f"{raw}: no song could be built (all skipped as bad)")
        t_built = time.perf_counter()
        export_to_hub_layout(
            dd,
            out,
            args.config,
            max_shard_size=args.max_shard_size,
            overwrite=args.overwrite,
            config_params=params,
        )
        t_done = time.perf_counter()
        rows = {split: len(ds) for split, ds in dd.items()}
        songs = {
            split: len(set(ds.data.column("id" if args.config == "songs" else "song_id").to_pylist()))
            for split, ds in dd.items()
        }
        del dd  # release the memory-mapped cache files before the folder is removed
    print(f"justlmd prepare: config '{args.config}' from {raw} -> {out}")
    for split in rows:
        print(f"  {split:<11} {rows[split]:>7} rows  from {songs[split]:>4} songs")
    if builder.skipped:
        print(f"  skipped {len(builder.skipped)} bad song(s):")
        for _song, reason in builder.skipped:
            print(f"    {reason}")
    print(f"  built in {t_built - t_start:.1f} s, exported in {t_done - t_built:.1f} s")
    print(f"  load with: datasets.load_dataset({str(out)!r})")
    return 0
