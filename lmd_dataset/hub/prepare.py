"""``justlmd prepare``: build JustLMD configs from a raw download, export the Hub layout, push it.

    justlmd prepare --raw /data/JustLMD --out justlmd --config all        # songs + clips + sliced
    justlmd prepare --raw /data/JustLMD --out justlmd --config all --push-to-hub ORG/justlmd [--private]
    justlmd prepare --out justlmd --push-to-hub ORG/justlmd --dry-run    # list what would be uploaded

``--config all`` writes ONE dataset folder with the three configs (``<out>/<config>/*.parquet``,
a card whose YAML ``configs:`` names each config's files), so that
``datasets.load_dataset("justlmd", "clips")`` works from the folder above ``--out`` and
``load_dataset("ORG/justlmd", "clips")`` once pushed. One ``--config`` writes that config alone
(``<out>/data/*.parquet``; ``load_dataset("<out>")``).

Songs without ``audio.wav`` (the public release has none) are built with ``audio = None`` and no
music features, and the summary and the card say so; ``--require-audio`` refuses them instead.

The build runs in a private, temporary ``datasets`` cache (so a rebuild never picks up stale
rows from an earlier run on edited raw files); the export is atomic (``--out`` is only created
when everything succeeded). ``--push-to-hub`` then uploads exactly the exported files
(:mod:`justlmd.lmd_dataset.hub.push`); with ``--dry-run`` it only lists them (paths and sizes) and
touches no network. Without ``--raw``, an existing export in ``--out`` is pushed as it is.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path
from typing import Any

from .builder import (
    DEFAULT_CLIP_FRAMES,
    DEFAULT_SLICED_SECONDS,
    DEFAULT_STRIDE_FRAMES,
    DEFAULT_VALIDATION_FRACTION,
)

CONFIGS = ("songs", "clips", "sliced")
ALL = "all"
AISTPP = "aistpp"  # --raw is an AIST++ folder (justlmd.lmd_dataset.hub.aistpp_builder)
#: The config ``load_dataset(<folder>)`` returns without a name in an all-configs export.
DEFAULT_CONFIG = "songs"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``justlmd prepare``."""
    parser.add_argument(
        "--raw",
        type=Path,
        default=None,
        help="raw folder holding Songs_*/<song>/ (leave out only to --push-to-hub an existing --out export)",
    )
    parser.add_argument("--out", required=True, type=Path, help="output folder (Parquet shards + README.md)")
    parser.add_argument(
        "--config",
        choices=(*CONFIGS, ALL, AISTPP),
        default="songs",
        help="which config to build (default: songs); 'all' writes songs, clips and sliced into one "
        "dataset folder (load_dataset(<out>, 'clips')); 'aistpp' reads --raw as an AIST++ folder "
        "(motions/*.npz: real dancers, no audio; test = held-out dancers)",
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
        "--require-audio",
        action="store_true",
        help="treat a song folder without audio.wav as bad (default: build it with audio = None and no "
        "music features, as the public release needs)",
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
    parser.add_argument(
        "--push-to-hub",
        metavar="ORG/NAME",
        default=None,
        help="upload the exported folder to this Hub dataset repo (created if missing; token from "
        "HF_TOKEN or `hf auth login`)",
    )
    parser.add_argument("--private", action="store_true", help="with --push-to-hub: create the repo private")
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="with --push-to-hub: list the files (paths and sizes) that would be uploaded; no network",
    )


def _params(args: argparse.Namespace, config: str) -> dict[str, Any]:
    """JustLMDConfig fields of ``config`` from the command line."""
    params: dict[str, Any] = {
        "validation_fraction": args.validation_fraction,
        "skip_bad_songs": bool(args.skip_bad_songs),
        "require_audio": bool(args.require_audio),
    }
    if args.validation_songs is not None:
        params["validation_songs"] = tuple(s.strip() for s in args.validation_songs.split(",") if s.strip())
    if config == "clips":
        params.update(clip_frames=args.clip_frames, stride_frames=args.stride_frames)
    if config == "sliced":
        params["sliced_seconds"] = args.sliced_seconds
    if config != "songs":
        params["clip_audio"] = not args.no_clip_audio
    return params


def _build(config: str, raw: Path, cache: str, params: dict[str, Any], skip_bad: bool):
    """(DatasetDict without empty splits, or None when every song was skipped; the builder)."""
    import datasets

    from .builder import BadSongError, JustLMD

    builder = JustLMD(config_name=config, data_dir=str(raw.resolve()), cache_dir=cache, **params)
    try:
        builder.download_and_prepare()
    except BadSongError as exc:
        if skip_bad:
            raise
        raise ValueError(f"{exc} (pass --skip-bad-songs to skip bad songs and build the rest)") from None
    except ValueError as exc:
        if skip_bad and "no usable song folder" in str(exc):
            return None, builder
        raise
    if not any(info.num_examples for info in builder.info.splits.values()):
        return None, builder
    # A split whose songs were all skipped as bad is left out rather than exported empty.
    dd = datasets.DatasetDict({k: v for k, v in builder.as_dataset().items() if len(v)})
    return (dd or None), builder


def _song_ids(ds) -> list[str]:
    return ds.data.column("id" if "id" in ds.features else "song_id").to_pylist()


def _summary(config: str, dd, skipped: list[str]) -> list[str]:
    """Rows per split of one config (``dd`` None: left out) and its skipped songs' reasons."""
    if dd is None:
        lines = [f"  config '{config}': left out, no song could be built for it"]
    else:
        lines = [f"  config '{config}':"]
        for split, ds in dd.items():
            lines.append(f"    {split:<11} {len(ds):>7} rows  from {len(set(_song_ids(ds))):>4} songs")
    if skipped:
        lines.append(f"    skipped {len(skipped)} bad song(s):")
        lines += [f"      {reason}" for reason in skipped]
    return lines


def _push(args: argparse.Namespace, out: Path) -> None:
    from .push import format_plan, push_folder_to_hub

    if args.dry_run:
        plan = push_folder_to_hub(out, args.push_to_hub, private=args.private, dry_run=True)
        print(format_plan(args.push_to_hub, plan, args.private))
        print("  (dry run: nothing was uploaded)")
        return
    info = push_folder_to_hub(out, args.push_to_hub, private=args.private)
    url = getattr(info, "commit_url", None) or getattr(info, "oid", None) or info
    print(f"  pushed {out} to the Hub dataset repo {args.push_to_hub}: {url}")
    print(f"  load with: datasets.load_dataset({args.push_to_hub!r}{_config_hint(out)})")


def _config_hint(out: Path) -> str:
    from .push import read_card_configs

    configs = read_card_configs(out)
    return ", 'clips'" if len(configs) > 1 and "clips" in configs else ""


def run(args: argparse.Namespace) -> int:
    """Build, export, (push) and print a summary (rows per split). Errors are ValueError/FileNotFoundError."""
    from .export import audio_status, export_configs_to_hub_layout, export_to_hub_layout

    out: Path = args.out.expanduser()
    if (args.dry_run or args.private) and not args.push_to_hub:
        raise ValueError("--dry-run and --private go with --push-to-hub ORG/NAME")
    if args.push_to_hub:
        from .push import check_repo_id

        check_repo_id(args.push_to_hub)  # before the (long) build
    if args.raw is None:
        if not args.push_to_hub:
            raise ValueError(
                "--raw is required (it may be left out only to --push-to-hub an existing export)"
            )
        if not out.is_dir():
            raise FileNotFoundError(
                f"--out {out}: folder not found (nothing to push; give --raw to build it)"
            )
        print(f"justlmd prepare: pushing the existing export {out}")
        _push(args, out)
        return 0

    raw: Path = args.raw.expanduser()
    if not raw.is_dir():
        raise FileNotFoundError(f"--raw {raw}: folder not found")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not args.overwrite:
        # Checked before the (long) build, not only by the atomic export at the end.
        raise FileExistsError(f"--out {out} exists and is not empty (pass --overwrite to replace it)")
    if out.resolve() == raw.resolve() or raw.resolve() in out.resolve().parents:
        raise ValueError(f"--out {out} must not be inside --raw {raw}")
    if args.config == AISTPP:
        return _run_aistpp(args, raw, out)
    configs = CONFIGS if args.config == ALL else (args.config,)
    params = {c: _params(args, c) for c in configs}

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="justlmd-prepare-") as cache:
        built, skipped = {}, {}
        for c in configs:
            dd, builder = _build(c, raw, cache, params[c], bool(args.skip_bad_songs))
            skipped[c] = [reason for _song, reason in builder.skipped]
            if dd is None and args.config != ALL:
                raise ValueError(f"{raw}: no song could be built (all skipped as bad)")
            if dd is not None:
                built[c] = dd
        if not built:
            raise ValueError(f"{raw}: no song could be built (all skipped as bad)")
        # A song that is bad for every config is reported once, the rest under its config.
        common = (
            [r for r in skipped[configs[0]] if all(r in skipped[c] for c in configs)]
            if len(configs) > 1
            else []
        )
        report: list[str] = []
        for c in configs:
            report += _summary(c, built.get(c), [r for r in skipped[c] if r not in common])
        if common:
            report.append(f"  skipped {len(common)} bad song(s) in every config:")
            report += [f"    {reason}" for reason in common]
        audio = audio_status(list(built.values()))
        t_built = time.perf_counter()
        if args.config == ALL:
            export_configs_to_hub_layout(
                built,
                out,
                default_config=DEFAULT_CONFIG if DEFAULT_CONFIG in built else None,
                max_shard_size=args.max_shard_size,
                overwrite=args.overwrite,
                config_params={c: params[c] for c in built},
            )
        else:
            export_to_hub_layout(
                built[args.config],
                out,
                args.config,
                max_shard_size=args.max_shard_size,
                overwrite=args.overwrite,
                config_params=params[args.config],
            )
        t_done = time.perf_counter()
        del built  # release the memory-mapped cache files before the folder is removed
    _print_summary(args, configs, raw, out, report, audio, t_built - t_start, t_done - t_built)
    if args.push_to_hub:
        _push(args, out)
    return 0


def _print_summary(
    args, configs, raw: Path, out: Path, report: list[str], audio, built_s: float, export_s: float
) -> None:
    """What was built (rows per split, skipped songs, songs without audio) and how to load it."""
    names = ", ".join(configs) if args.config == ALL else args.config
    print(f"justlmd prepare: config{'s' if args.config == ALL else ''} '{names}' from {raw} -> {out}")
    print("\n".join(report))
    if audio.without:
        n, total = len(audio.without), len(audio.songs)
        print(
            f"  {n} of {total} songs have no audio.wav: built with audio = None and no music features "
            "(noted in the card; --require-audio refuses such songs):"
        )
        print("    " + ", ".join(audio.without[:20]) + (f", ... ({n - 20} more)" if n > 20 else ""))
    print(f"  built in {built_s:.1f} s, exported in {export_s:.1f} s")
    if args.config == ALL:
        print(f"  load with: datasets.load_dataset({str(out)!r}, 'clips')  # or 'songs', 'sliced'")
        print(f"         or, run from {out.resolve().parent}: datasets.load_dataset({out.name!r}, 'clips')")
    else:
        print(f"  load with: datasets.load_dataset({str(out)!r})")


def _run_aistpp(args: argparse.Namespace, raw: Path, out: Path) -> int:
    """``--config aistpp``: build :class:`~justlmd.lmd_dataset.hub.aistpp_builder.AISTPP` and export it."""
    import datasets

    from ..ingest.aistpp import CREDIT, HELD_OUT_DANCERS
    from .aistpp_builder import AISTPP, CONFIG_NAME
    from .export import export_to_hub_layout

    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="justlmd-prepare-") as cache:
        builder = AISTPP(data_dir=str(raw.resolve()), cache_dir=cache)
        builder.download_and_prepare()
        dd = datasets.DatasetDict(builder.as_dataset())
        export_to_hub_layout(
            dd, out, CONFIG_NAME, max_shard_size=args.max_shard_size, overwrite=args.overwrite,
            config_params={"held_out_dancers": list(HELD_OUT_DANCERS)}, license="cc-by-4.0",
            pretty_name="AIST++ real dance (motion only, cleaned)", source=CREDIT,
        )  # fmt: skip
        report = _summary(CONFIG_NAME, dd, [])
        del dd
    print(f"justlmd prepare: config '{CONFIG_NAME}' from {raw} -> {out}")
    print("\n".join(report))
    print(
        f"  built and exported in {time.perf_counter() - t_start:.1f} s; no audio (AIST++'s music is not here)"
    )
    print(f"  load with: datasets.load_dataset({str(out)!r})")
    print(f"  credit (CC BY 4.0): {CREDIT}")
    if args.push_to_hub:
        _push(args, out)
    return 0
