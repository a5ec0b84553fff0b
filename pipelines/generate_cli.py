"""``justlmd generate SONG --lyrics FILE --out OUT.npz``: one dance from the command line.

The result is the same, bit for bit, as ``LMDPipeline.from_pretrained(model)(song, lyrics, ...,
generator=torch.Generator().manual_seed(seed))`` with the same arguments.

Editing an earlier dance (``--from dance.npz`` or ``.bvh``; an npz written here records the song
time it starts at, which ``--start`` then defaults to)::

    justlmd generate SONG --lyrics L --from dance.npz --keep upper-body --out legs.npz
    justlmd generate SONG --lyrics L --from dance.npz --redance 10:15 --seed 3 --out new.npz
    justlmd generate SONG --lyrics L --from dance.npz --continue --duration 20 --out longer.npz

``--keep`` (repeatable, kept parts add up): ``upper-body``, ``lower-body``, ``legs``, ``arms``,
``head``, ``root-path``, ``frames:A-B`` (frames of the --from motion, end exclusive) or
``joints:NAME,NAME``; ``--redance A:B`` re-dances song seconds A to B and keeps the rest.
``--continue`` dances on from where --from ends (its last ``--context`` seconds are kept) and
writes the earlier dance followed by the new part: one seamless npz. ``--num-dances N`` writes N
files ``OUT_0.npz`` ... ``OUT_{N-1}.npz`` (one per dance, each readable by every exporter).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

# The bundled models live where both front ends (this CLI, the demo) import them; the names stay
# importable from here.
from .bundled import DEFAULT_MODEL, FAST_MODEL, default_model_path, fast_model_path  # noqa: F401
from .sampler_flags import add_sampler_arguments, check_interval_flags, resolve_sampler_flags


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("song", help="audio file (wav, mp3, ogg, flac)")
    p.add_argument("--lyrics", help="timed lyrics: .lrc, .srt, .json, or .txt (plain lines, spread evenly)")
    p.add_argument("--out", required=True, help="output .npz (AIST++ keys smpl_poses, smpl_trans, fps)")
    p.add_argument(
        "--model",
        default=None,
        help="pipeline folder (default: the bundled distilled student lmd-synth-tiny-fast, the same default "
        "as the demo: 4 DDIM steps with guidance built in, about 6x faster than the 50-step teacher at "
        "close quality, see the README's Results; --teacher for the teacher)",
    )
    p.add_argument(
        "--teacher",
        action="store_true",
        help="use the bundled 50-step teacher lmd-synth-tiny (guidance 2 / lyrics 1) instead of the student",
    )
    p.add_argument(
        "--fast", action="store_true", help="the bundled distilled student (the default; kept for scripts)"
    )
    p.add_argument(
        "--start",
        type=float,
        default=None,
        help="audio time (s) of the first frame (default 0, or where the --from dance starts / ends with --continue)",
    )
    p.add_argument("--duration", type=float, default=None, help="seconds to generate (default: to the end)")
    add_sampler_arguments(p)
    p.add_argument(
        "--scheduler", default=None, help="ddim|ddpm|dpmsolver|unipc|euler (default: the pipeline's)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    p.add_argument("--device", default=None, help="torch device, e.g. cuda (default: cpu)")
    p.add_argument(
        "--no-foot-lock",
        dest="foot_lock",
        action="store_false",
        help="keep the raw model motion: no foot-contact clean-up (planted feet locked by leg IK)",
    )
    p.add_argument(
        "--no-beat-snap",
        dest="beat_snap",
        action="store_false",
        help="keep the model's own timing: do not re-time the dance onto the song's tracked beats",
    )
    e = p.add_argument_group("editing an earlier dance")
    e.add_argument(
        "--from", dest="from_motion", default=None, help="the dance to edit or continue (.npz or .bvh)"
    )
    e.add_argument(
        "--keep",
        action="append",
        default=None,
        help="what to keep of --from: upper-body|lower-body|legs|arms|head|root-path|frames:A-B|joints:A,B "
        "(repeatable)",
    )
    e.add_argument(
        "--redance", default=None, help="A:B: re-dance song seconds A to B of --from, keep the rest"
    )
    e.add_argument(
        "--continue",
        dest="continue_dance",
        action="store_true",
        help="dance on from the end of --from (writes the earlier dance followed by the new part)",
    )
    e.add_argument(
        "--context",
        type=float,
        default=2.0,
        help="seconds of --from the continuation sees (default: %(default)s)",
    )
    p.add_argument(
        "--num-dances", type=int, default=1, help="dances to generate: N files OUT_0.npz ... (default 1)"
    )


def run(args: argparse.Namespace) -> int:
    """``justlmd generate``: every input checked before the model loads, then one call of the
    pipeline, then the npz files and a JSON summary on stdout."""
    import torch

    from justlmd.lmd_dataset.core.skeleton import FPS

    from ._inputs import check_number, check_whole, resolve_device
    from .pipeline_lmd import load_pipeline

    # Everything that can be wrong with the inputs is checked here, before the model is loaded
    # (seconds) and long before the generation ends.
    out, outs = _check_outputs(args)
    steps = None if args.steps is None else check_whole("--steps", args.steps)
    guidance = None if args.guidance is None else check_number("--guidance", args.guidance)
    lyrics_guidance = (
        None if args.lyrics_guidance is None else check_number("--lyrics-guidance", args.lyrics_guidance)
    )
    intervals = check_interval_flags(args)
    duration = check_number("--duration", args.duration, positive=True, allow_none=True)
    edit = _edit_request(args, duration)
    start = args.start if args.start is not None else (edit["start"] if edit else 0.0)
    start = check_number("--start", start, minimum=0.0)
    if edit and edit["kind"] == "edit":
        duration = edit["known"].num_frames / FPS if duration is None else duration
    device = resolve_device(args.device, "--device") if args.device else None
    model = _choose_model(args)
    audio_seconds = _check_song(args, start, duration)
    if edit and edit["kind"] == "continue":  # the span widens by the context: the pipeline reads the song
        excerpt, num_lines = None, _count_lyric_lines(args, audio_seconds)
    else:  # decoded, parsed and checked once, before the model loads; the pipeline dances it as it is
        from .pipeline_lmd import prepare_excerpt

        excerpt = prepare_excerpt(args.song, args.lyrics or None, start=start, duration=duration)
        num_lines = sum(1 for ln in excerpt.lines if ln.text.strip())
    if edit and edit["kind"] == "edit":
        edit["mask"] = _edit_mask(args, edit["known"], start, duration)

    pipe = load_pipeline(model, device)
    if args.scheduler:
        from justlmd.models.diffusion import swap_sampler

        pipe.scheduler = swap_sampler(pipe.scheduler, args.scheduler)
    # What this model runs with (its own steps and, for a student, its folded guidance; other
    # guidance for a student warns here, once), recorded in the npz as such.
    settings = resolve_sampler_flags(pipe, model, steps, guidance, lyrics_guidance, intervals)
    t0 = time.time()
    span = {"audio": excerpt} if excerpt is not None else {
        "audio": args.song, "lyrics": args.lyrics, "start": start, "duration": duration
    }  # fmt: skip
    result = pipe(
        **span,
        **settings,
        generator=torch.Generator().manual_seed(args.seed),
        foot_lock=getattr(args, "foot_lock", True),
        beat_snap=getattr(args, "beat_snap", True),
        num_dances_per_prompt=len(outs),
        **_edit_kwargs(edit),
    )
    seconds = time.time() - t0
    written, edit_info = _write_dances(args, outs, result, model, settings, pipe, edit)
    info = {
        "out": str(out) if len(outs) == 1 else [str(o) for o in outs],
        **written,
        "lyric_lines": len(result.lyrics),
        "lyric_lines_outside": num_lines - sum(1 for ln in result.lyrics if ln.text.strip()),
        "wall_seconds": round(seconds, 2),
        "model": str(model),
        "foot_lock": getattr(args, "foot_lock", True),
        "beat_snap": _beat_snapped(args, edit),
        **edit_info,
    }
    print(json.dumps(info, indent=2))
    return 0


def _check_outputs(args: argparse.Namespace) -> tuple[Path, list[Path]]:
    """``(--out, the files to write)``: one npz, or ``OUT_0.npz`` ... for ``--num-dances``."""
    from ._inputs import check_whole
    from .export import check_destination

    out = Path(args.out)
    if out.suffix.lower() != ".npz":
        raise ValueError(f"--out must end in .npz, got {out}")
    num_dances = check_whole("--num-dances", getattr(args, "num_dances", 1))
    outs = (
        [out]
        if num_dances == 1
        else [out.with_name(f"{out.stem}_{i}{out.suffix}") for i in range(num_dances)]
    )
    for o in [out, *outs[1:]]:
        try:
            check_destination(o)
        except PermissionError as exc:
            raise PermissionError(f"--out: {exc}") from None
    return out, outs


def _choose_model(args: argparse.Namespace) -> Path:
    """The pipeline folder: ``--model``, else the bundled student (``--teacher``: the bundled
    diffusion model); the scheduler name checked too."""
    if args.scheduler:
        from justlmd.models.diffusion import SCHEDULERS

        if args.scheduler.lower().strip() not in SCHEDULERS:
            raise ValueError(f"--scheduler {args.scheduler!r}: choose one of {', '.join(SCHEDULERS)}")
    fast, teacher = getattr(args, "fast", False), getattr(args, "teacher", False)
    if fast and teacher:
        raise ValueError("--fast and --teacher pick different bundled models: give one")
    if (fast or teacher) and args.model:
        raise ValueError(
            f"--{'fast' if fast else 'teacher'} picks a bundled model: leave out --model (or pass that folder as --model)"
        )
    if fast and fast_model_path() is None:
        raise FileNotFoundError(f"--fast: the bundled distilled student is missing at {FAST_MODEL}")
    if args.model:
        model = Path(args.model)
    elif teacher or fast_model_path() is None:
        model = default_model_path()
    else:
        model = FAST_MODEL
    if not (model / "model_index.json").is_file():
        # diffusers would raise an OSError (a traceback) or try the hub for a missing folder.
        raise FileNotFoundError(
            f"--model {model}: no model_index.json there; pass a folder written by "
            "LMDPipeline.save_pretrained or justlmd train"
        )
    return model


def _check_song(args: argparse.Namespace, start: float, duration: float | None) -> float:
    """The excerpt must lie in the song (from the file's header, which also names a missing or
    undecodable file); returns the song's length in seconds."""
    from justlmd.lmd_dataset.core.music import audio_duration
    from justlmd.lmd_dataset.core.skeleton import FPS

    from .pipeline_lmd import MIN_AUDIO_SECONDS

    audio_seconds = audio_duration(args.song)
    if start >= audio_seconds:
        raise ValueError(f"--start {start:g} s is at or after the end of {args.song} ({audio_seconds:.2f} s)")
    available = audio_seconds - start if duration is None else min(duration, audio_seconds - start)
    if available * FPS < FPS * MIN_AUDIO_SECONDS - 1e-6:
        raise ValueError(
            f"--start {start:g} s and --duration leave {available:.2f} s of {args.song} "
            f"({audio_seconds:.2f} s long); at least {MIN_AUDIO_SECONDS:g} s is needed"
        )
    return audio_seconds


def _count_lyric_lines(args: argparse.Namespace, audio_seconds: float) -> int:
    """The lyric times must lie in the audio; returns the number of non-empty lines (for a
    continuation, whose song the pipeline reads itself)."""
    import warnings

    from justlmd.lmd_dataset.core.lyrics import lyrics_from_any

    from ._inputs import check_lyric_times

    if not args.lyrics:
        return 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the pipeline reads them again and says it once
        lines = lyrics_from_any(Path(args.lyrics), duration=audio_seconds)
    check_lyric_times(lines, audio_seconds, args.lyrics)
    return sum(1 for ln in lines if ln.text.strip())


def _write_dances(
    args, outs: list[Path], result, model: Path, settings: dict, pipe, edit
) -> tuple[dict, dict]:
    """Each dance as an npz with its metadata (a continuation joined to what it continues);
    returns the summary's frame fields and its edit fields."""
    edit_info = {}
    if edit:
        edit_info = {"edit": edit["kind"], "from": str(args.from_motion)}
        if edit["kind"] == "edit":
            edit_info["kept"] = str(edit["mask"])
        else:
            edit_info["context_seconds"] = float(args.context)
    from .outputs import npz_metadata

    for i, path in enumerate(outs):
        motion = result.motion(i)
        meta = npz_metadata(result, i, **_settings(args, model, settings, pipe, edit), **edit_info)
        if edit and edit["kind"] == "continue":
            motion, meta = _joined(edit["known"], motion, meta, result)
        motion.save_npz(path, metadata=meta)
    frames = {
        "frames": motion.num_frames,
        "seconds_of_dance": round(motion.duration, 3),
        "audio_start": float(meta["audio_start"]),
    }
    return frames, edit_info


def _settings(args, model, settings: dict, pipe, edit=None) -> dict:
    return dict(
        written_by="justlmd generate",
        audio=str(args.song),
        lyrics_file=str(args.lyrics) if args.lyrics else None,
        model=str(model),
        seed=int(args.seed),
        steps=settings["num_inference_steps"],
        guidance=settings["guidance_scale"],
        lyrics_guidance=settings["lyrics_guidance_scale"],
        # None for a distilled model (its guidance is folded in), else the guided fraction of
        # the steps (guidance_start, guidance_end) and the same for the lyrics term (g_l) alone.
        guidance_interval=None
        if pipe.distillation
        else [settings["guidance_start"], settings["guidance_end"]],
        lyrics_guidance_interval=None
        if pipe.distillation
        else [settings["lyrics_guidance_start"], settings["lyrics_guidance_end"]],
        scheduler=args.scheduler or type(pipe.scheduler).__name__,
        foot_lock=bool(getattr(args, "foot_lock", True)),
        beat_snap=_beat_snapped(args, edit),
    )


def _beat_snapped(args: argparse.Namespace, edit) -> bool:
    """Whether the dance was re-timed onto the beats: asked for, and not an edit or a
    continuation (the pipeline keeps their timing, see ``LMDPipeline.__call__``)."""
    return bool(getattr(args, "beat_snap", True)) and not edit


def _edit_request(args: argparse.Namespace, duration: float | None) -> dict | None:
    """What ``--from`` / ``--keep`` / ``--redance`` / ``--continue`` ask for (checked, the dance
    read), or None for a plain generation."""
    from ._inputs import check_number
    from .editing import load_known_motion

    keep, span = getattr(args, "keep", None), getattr(args, "redance", None)
    cont, src = getattr(args, "continue_dance", False), getattr(args, "from_motion", None)
    if src is None:
        if keep or span or cont:
            flag = "--keep" if keep else "--redance" if span else "--continue"
            raise ValueError(f"{flag} needs --from DANCE (the .npz or .bvh to edit)")
        return None
    known = load_known_motion(src, "--from")
    if cont:
        if keep or span:
            raise ValueError(
                "--continue dances on after --from; it cannot be combined with --keep or --redance"
            )
        check_number("--context", args.context, positive=True)
        if known.end is None and args.start is None:
            raise ValueError(
                f"--continue: {src} does not record where it is in the song; pass --start (the song time "
                "where it ends)"
            )
        return {"kind": "continue", "known": known, "start": known.end, "context": float(args.context)}
    if not keep and not span:
        raise ValueError("--from needs --keep, --redance or --continue (what to do with the dance)")
    return {"kind": "edit", "known": known, "start": known.start if known.start is not None else 0.0}


def _keep_flag(text: str):
    from .editing import keep_frames, keep_joints, keep_root_path

    t = text.strip().lower()
    if t == "root-path":
        return keep_root_path()
    if t.startswith("frames:"):
        try:
            a, b = (int(v) for v in t[len("frames:") :].split("-"))
        except ValueError:
            raise ValueError(
                f"--keep {text}: write frames:A-B with whole frame numbers, e.g. frames:0-90"
            ) from None
        return keep_frames(a, b)
    try:
        if t.startswith("joints:"):
            return keep_joints([n.strip() for n in text.split(":", 1)[1].split(",") if n.strip()])
        return keep_joints(t)
    except ValueError as exc:
        raise ValueError(f"--keep {text}: {exc}") from None


def _edit_mask(args: argparse.Namespace, known, start: float, duration: float):
    """The keep-mask of ``--keep`` (union) and ``--redance`` (everything outside the span),
    checked against the --from dance."""
    import math

    from justlmd.lmd_dataset.core.skeleton import FPS

    from .editing import redance, resolve_mask

    frames = int(math.floor(duration * FPS + 1e-6))
    if known.num_frames != frames:
        raise ValueError(
            f"--from has {known.num_frames} frames ({known.num_frames / FPS:.2f} s) but --duration asks for "
            f"{frames} ({duration:g} s): leave --duration out to edit the whole dance"
        )
    mask = None
    for k in args.keep or []:
        m = _keep_flag(k)
        mask = m if mask is None else mask | m
    if args.redance:
        try:
            a, b = (float(v) for v in args.redance.split(":"))
        except ValueError:
            raise ValueError(
                f"--redance {args.redance}: write A:B in seconds of song time, e.g. 10:15"
            ) from None
        end = start + frames / FPS
        if not (start - 1e-6 <= a < b <= end + 1e-6) or (b - a) * FPS < 1:
            raise ValueError(
                f"--redance {args.redance}: the span must lie inside the dance (song {start:.2f}-{end:.2f} s) "
                "and last at least a frame"
            )
        m = redance(a - start, min(b, end) - start)
        mask = m if mask is None else mask | m
    flag = "--keep" if args.keep else "--redance"
    try:
        resolve_mask(mask, frames, name=flag)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(flag) else f"{flag}: {msg}") from None
    return mask


def _edit_kwargs(edit: dict | None) -> dict:
    if not edit:
        return {}
    if edit["kind"] == "edit":
        return {"motion": edit["known"].features, "motion_mask": edit["mask"]}
    return {"continue_from": edit["known"].source, "context_seconds": edit["context"]}


def _joined(known, motion, meta: dict, result):
    """The earlier dance followed by the continuation, as one Motion, and its metadata."""
    import numpy as np

    from justlmd.lmd_dataset.core.motion import Motion

    prev = known.motion if known.motion is not None else Motion.from_features(known.features)
    joined = Motion(
        np.concatenate([prev.poses, motion.poses]), np.concatenate([prev.trans, motion.trans]), motion.fps
    )
    start = known.start if known.start is not None else float(result.start) - prev.duration
    lyrics = list(known.metadata.get("lyrics") or [])
    seen = {(d.get("text"), d.get("start"), d.get("end")) for d in lyrics if isinstance(d, dict)}
    lyrics += [d for d in meta["lyrics"] if (d.get("text"), d.get("start"), d.get("end")) not in seen]
    meta = {**meta, "audio_start": float(start), "duration": joined.duration, "lyrics": lyrics}
    meta["continued_at"] = float(result.start)
    return joined, meta
