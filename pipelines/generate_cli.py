"""``justlmd generate SONG --lyrics FILE --out OUT.npz``: one dance from the command line.

The result is the same, bit for bit, as ``LMDPipeline.from_pretrained(model)(song, lyrics, ...,
generator=torch.Generator().manual_seed(seed))`` with the same arguments.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

DEFAULT_MODEL = Path(__file__).resolve().parent / "pretrained" / "lmd-synth-tiny"


def default_model_path() -> Path:
    """The bundled pipeline folder (trained on LMD-Synth; see its README.md)."""
    if not (DEFAULT_MODEL / "model_index.json").is_file():
        raise FileNotFoundError(
            f"the bundled model is missing at {DEFAULT_MODEL}; pass --model DIR (a folder written by "
            "LMDPipeline.save_pretrained or justlmd train)"
        )
    return DEFAULT_MODEL


def npz_metadata(result, index: int = 0, **settings) -> dict:
    """What the exporters and a later edit need from a generation, for ``Motion.save_npz``:
    ``audio_start`` (song time of frame 0, seconds), ``duration`` (seconds), ``fps`` and the
    ``lyrics`` used (song time), plus ``settings`` (model, seed, steps, ...)."""
    frames = int(result.poses[index].shape[0]) if result.poses is not None else 0
    return {
        "audio_start": float(result.start),
        "duration": frames / float(result.fps),
        "fps": float(result.fps),
        "lyrics": [ln.to_dict() for ln in result.lyrics],
        **settings,
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("song", help="audio file (wav, mp3, ogg, flac)")
    p.add_argument("--lyrics", help="timed lyrics: .lrc, .srt, .json, or .txt (plain lines, spread evenly)")
    p.add_argument("--out", required=True, help="output .npz (AIST++ keys smpl_poses, smpl_trans, fps)")
    p.add_argument("--model", default=None, help="pipeline folder (default: the bundled LMD-Synth model)")
    p.add_argument("--start", type=float, default=0.0, help="audio time (s) of the first frame")
    p.add_argument("--duration", type=float, default=None, help="seconds to generate (default: to the end)")
    p.add_argument("--steps", type=int, default=50, help="inference steps (default: %(default)s)")
    p.add_argument("--guidance", type=float, default=2.0, help="guidance scale (default: %(default)s)")
    p.add_argument(
        "--lyrics-guidance", type=float, default=1.0, help="extra lyrics guidance (default: %(default)s)"
    )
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


def run(args: argparse.Namespace) -> int:
    import warnings

    import torch

    from lmd_dataset.lyrics import lyrics_from_any
    from lmd_dataset.music import audio_duration
    from lmd_dataset.skeleton import FPS

    from ._inputs import check_lyric_times, check_number, check_whole, resolve_device
    from .export._common import check_destination
    from .pipeline_lmd import MIN_AUDIO_SECONDS, load_pipeline

    # Everything that can be wrong with the inputs is checked here, before the model is loaded
    # (seconds) and long before the generation ends.
    out = Path(args.out)
    if out.suffix.lower() != ".npz":
        raise ValueError(f"--out must end in .npz, got {out}")
    try:
        check_destination(out)
    except PermissionError as exc:
        raise PermissionError(f"--out: {exc}") from None
    steps = check_whole("--steps", args.steps)
    guidance = check_number("--guidance", args.guidance)
    lyrics_guidance = check_number("--lyrics-guidance", args.lyrics_guidance)
    start = check_number("--start", args.start, minimum=0.0)
    duration = check_number("--duration", args.duration, positive=True, allow_none=True)
    device = resolve_device(args.device, "--device") if args.device else None
    if args.scheduler:
        from models.diffusion import SCHEDULERS

        if args.scheduler.lower().strip() not in SCHEDULERS:
            raise ValueError(f"--scheduler {args.scheduler!r}: choose one of {', '.join(SCHEDULERS)}")
    model = Path(args.model) if args.model else default_model_path()
    if not (model / "model_index.json").is_file():
        # diffusers would raise an OSError (a traceback) or try the hub for a missing folder.
        raise FileNotFoundError(
            f"--model {model}: no model_index.json there; pass a folder written by "
            "LMDPipeline.save_pretrained or justlmd train"
        )
    # The header's length (names the file when it is missing or undecodable); the pipeline then
    # decodes only the excerpt and the music context around it where the container allows it.
    audio_seconds = audio_duration(args.song)
    if start >= audio_seconds:
        raise ValueError(f"--start {start:g} s is at or after the end of {args.song} ({audio_seconds:.2f} s)")
    available = audio_seconds - start if duration is None else min(duration, audio_seconds - start)
    if available * FPS < FPS * MIN_AUDIO_SECONDS - 1e-6:
        raise ValueError(
            f"--start {start:g} s and --duration leave {available:.2f} s of {args.song} "
            f"({audio_seconds:.2f} s long); at least {MIN_AUDIO_SECONDS:g} s is needed"
        )
    num_lines = 0
    if args.lyrics:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the pipeline reads them again and says it once
            lines = lyrics_from_any(Path(args.lyrics), duration=audio_seconds)
        check_lyric_times(lines, audio_seconds, args.lyrics)
        num_lines = sum(1 for ln in lines if ln.text.strip())

    pipe = load_pipeline(model, device)
    if args.scheduler:
        from models.diffusion import make_scheduler

        # Keep the noise schedule the model was trained with; only the sampler changes.
        cfg = pipe.scheduler.config
        schedule = {
            k: cfg[k]
            for k in ("num_train_timesteps", "beta_schedule", "beta_start", "beta_end", "trained_betas")
            if k in cfg
        }
        pipe.scheduler = make_scheduler(args.scheduler, **schedule)
    t0 = time.time()
    result = pipe(
        args.song,
        args.lyrics,
        start=start,
        duration=duration,
        num_inference_steps=steps,
        guidance_scale=guidance,
        lyrics_guidance_scale=lyrics_guidance,
        generator=torch.Generator().manual_seed(args.seed),
        foot_lock=getattr(args, "foot_lock", True),
    )
    seconds = time.time() - t0
    motion = result.motion(0)
    metadata = npz_metadata(
        result,
        written_by="justlmd generate",
        audio=str(args.song),
        lyrics_file=str(args.lyrics) if args.lyrics else None,
        model=str(model),
        seed=int(args.seed),
        steps=steps,
        guidance=guidance,
        lyrics_guidance=lyrics_guidance,
        scheduler=args.scheduler or type(pipe.scheduler).__name__,
        foot_lock=bool(getattr(args, "foot_lock", True)),
    )
    motion.save_npz(out, metadata=metadata)
    info = {
        "out": str(out),
        "frames": motion.num_frames,
        "seconds_of_dance": round(motion.duration, 3),
        "audio_start": start,
        "lyric_lines": len(result.lyrics),
        "lyric_lines_outside": num_lines - sum(1 for ln in result.lyrics if ln.text.strip()),
        "wall_seconds": round(seconds, 2),
        "model": str(model),
        "foot_lock": getattr(args, "foot_lock", True),
    }
    print(json.dumps(info, indent=2))
    return 0
