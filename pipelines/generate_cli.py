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


def run(args: argparse.Namespace) -> int:
    import torch

    from .pipeline_lmd import load_pipeline

    out = Path(args.out)
    if out.suffix.lower() != ".npz":
        raise ValueError(f"--out must end in .npz, got {out}")
    model = Path(args.model) if args.model else default_model_path()
    if not (model / "model_index.json").is_file():
        # diffusers would raise an OSError (a traceback) or try the hub for a missing folder.
        raise FileNotFoundError(
            f"--model {model}: no model_index.json there; pass a folder written by "
            "LMDPipeline.save_pretrained or justlmd train"
        )
    pipe = load_pipeline(model, args.device)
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
        start=args.start,
        duration=args.duration,
        num_inference_steps=args.steps,
        guidance_scale=args.guidance,
        lyrics_guidance_scale=args.lyrics_guidance,
        generator=torch.Generator().manual_seed(args.seed),
    )
    seconds = time.time() - t0
    motion = result.motion(0)
    motion.save_npz(out)
    info = {
        "out": str(out),
        "frames": motion.num_frames,
        "seconds_of_dance": round(motion.duration, 3),
        "audio_start": args.start,
        "lyric_lines": len(result.lyrics),
        "wall_seconds": round(seconds, 2),
        "model": str(model),
    }
    print(json.dumps(info, indent=2))
    return 0
