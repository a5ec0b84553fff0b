"""``justlmd export``: convert a motion file to a video, BVH, SMPL npz, EasyMocap JSON or glTF.

An npz written by ``justlmd generate`` records where in the song its frame 0 is and the lyrics
it danced to (``justlmd.lmd_dataset.core.motion.read_npz_metadata``): the mp4 export plays the song from that
point and shows those lyrics unless ``--audio-offset`` / ``--lyrics`` say otherwise.

Examples::

    justlmd export dance.npz --to mp4 --audio song.wav
    justlmd export dance.npz --to mp4 --audio song.wav --lyrics song.lrc --audio-offset first-lyric
    justlmd export smplfull.json --to bvh --out dance.bvh
    justlmd export dance.bvh --to glb
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from ._common import check_destination

FORMATS = ("mp4", "bvh", "npz", "json", "glb")
_SUFFIX = {"mp4": ".mp4", "bvh": ".bvh", "npz": ".npz", "json": ".smplfull.json", "glb": ".glb"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "motion", metavar="MOTION", help="motion file: .npz (AIST++ keys), EasyMocap smplfull .json, or .bvh"
    )
    parser.add_argument("--to", required=True, choices=FORMATS, dest="fmt", help="output format")
    parser.add_argument("--out", default=None, help="output path (default: MOTION with the format's suffix)")
    parser.add_argument(
        "--audio", default=None, help="mp4 only: the song to mux in (any format ffmpeg/libsndfile reads)"
    )
    parser.add_argument(
        "--lyrics",
        default=None,
        help="mp4 only: timed lyrics (LRC, SRT or JSON) shown as captions (default: the lyrics "
        "recorded in the npz by justlmd generate)",
    )
    parser.add_argument(
        "--audio-offset",
        default=None,
        help="mp4 only: song time in seconds at motion frame 0, or 'first-lyric' for the JustLMD "
        "convention (frame 0 = the first LRC timestamp); default: the audio start recorded in the "
        "npz by justlmd generate, else 0",
    )
    parser.add_argument("--width", type=int, default=640, help="mp4 only: width in pixels (even)")
    parser.add_argument("--height", type=int, default=480, help="mp4 only: height in pixels (even)")
    parser.add_argument(
        "--body",
        choices=("stick", "mannequin"),
        default="stick",
        help="mp4 and glb: a stick figure (default) or the mannequin-x convex body",
    )
    parser.add_argument(
        "--units", choices=("cm", "m"), default="cm", help="bvh only: length unit (default cm)"
    )


def load_motion(path: str | Path):
    """Read a ``Motion`` from .npz (AIST++), EasyMocap .json or .bvh (SMPL hierarchy)."""
    from justlmd.lmd_dataset.core.motion import Motion

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"motion file not found: {path}")
    if path.suffix.lower() == ".bvh":
        from .bvh import read_bvh

        return read_bvh(path).to_motion()
    return Motion.load(path)


def _default_out(src: Path, fmt: str) -> Path:
    name = src.name
    for suffix in (".smplfull.json", ".json", ".npz", ".bvh"):
        if name.lower().endswith(suffix):
            name = name[: -len(suffix)]
            break
    return src.with_name(name + _SUFFIX[fmt])


def _parse_offset(value: str, lyrics) -> float:
    if value.strip().lower() in ("first-lyric", "first_lyric", "lrc"):
        if not lyrics:
            raise ValueError("--audio-offset first-lyric needs --lyrics with at least one timed line")
        return float(min(line.start for line in lyrics))
    try:
        return float(value)
    except ValueError:
        raise ValueError(
            f"--audio-offset must be a number of seconds or 'first-lyric', got {value!r}"
        ) from None


def recorded_offset(meta: dict, src: Path) -> float | None:
    """The audio start (s) that ``justlmd generate`` recorded in ``src``'s metadata, or None."""
    if meta.get("audio_start") is None:
        return None
    value = meta["audio_start"]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{src}: the recorded audio_start must be a number of seconds, got {value!r}")
    return float(value)


def recorded_lyrics(meta: dict, src: Path):
    """The lyric lines recorded in ``src``'s metadata (song time), or None."""
    if not meta.get("lyrics"):
        return None
    from justlmd.lmd_dataset.core.lyrics import lyrics_from_any

    try:
        return lyrics_from_any(meta["lyrics"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{src}: the recorded lyrics are not valid ({exc})") from None


def run(args: argparse.Namespace) -> int:
    src = Path(args.motion)
    fmt = args.fmt
    out = Path(args.out) if args.out else _default_out(src, fmt)
    if out.resolve() == src.resolve():
        raise ValueError(f"refusing to overwrite the input {src}; pass --out")
    if fmt != "mp4":
        used = [
            flag
            for flag, v in (
                ("--audio", args.audio),
                ("--lyrics", args.lyrics),
                ("--audio-offset", args.audio_offset),
            )
            if v is not None
        ]
        if used:
            raise ValueError(f"{' and '.join(used)} only apply to --to mp4")
    check_destination(out)  # before reading or rendering anything
    motion = load_motion(src)
    meta: dict = {}
    if src.suffix.lower() == ".npz" and fmt in ("npz", "mp4"):  # only these use it
        from justlmd.lmd_dataset.core.motion import read_npz_metadata

        meta = read_npz_metadata(src)
    t0 = time.perf_counter()
    note = ""
    if fmt == "npz":
        motion.save_npz(out, metadata=meta or None)
    elif fmt == "json":
        from justlmd.lmd_dataset.core.easymocap import write_smplfull

        write_smplfull(out, motion)
    elif fmt == "bvh":
        from .bvh import write_bvh

        write_bvh(out, motion, units=args.units)
    elif fmt == "glb":
        from .gltf import write_glb

        write_glb(out, motion, body=args.body)
    else:
        from .video import render_video

        lyrics = None
        if args.lyrics:
            from justlmd.lmd_dataset.core.lyrics import read_lyrics

            lyrics = read_lyrics(Path(args.lyrics))
        else:
            lyrics = recorded_lyrics(meta, src)
        if args.audio_offset is not None:
            offset = _parse_offset(str(args.audio_offset), lyrics)
        else:
            recorded = recorded_offset(meta, src)
            offset = 0.0 if recorded is None else recorded
            if recorded is not None:
                note = f"; song from {offset:.2f} s as recorded in {src.name}"
        render_video(
            out,
            motion,
            audio=args.audio,
            lyrics=lyrics,
            audio_offset=offset,
            width=args.width,
            height=args.height,
            style=args.body,
        )
    dt = time.perf_counter() - t0
    print(
        f"wrote {out} ({fmt}, {motion.num_frames} frames at {motion.fps:g} fps, {motion.duration:.2f} s) "
        f"in {dt:.1f} s{note}"
    )
    return 0
