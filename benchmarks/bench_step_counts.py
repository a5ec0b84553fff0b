"""Benchmark: does a sampler give a clean dance at every step count?

One song is danced by a pipeline at several step counts with several samplers (beat snap off,
so the raw output is scored). For each it prints the mean joint and root speed of the dance
(m/s at the dance's fps) and the 99th percentile of the root's frame-to-frame movement (cm): a
step count whose last step leaves noise in the output shows as a much faster, jittery root
(diffusers' DDIM stopped at time 0 for 6, 7, 11, 13, 15 or 60 of 1000 steps until stop 34).

    python benchmarks/bench_step_counts.py --audio song.wav
    python benchmarks/bench_step_counts.py --model pipelines/pretrained/lmd-synth3-tiny-fast --steps 4,6,7,8
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

DEFAULT_MODEL = REPO / "pipelines" / "pretrained" / "lmd-synth3-tiny"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    p.add_argument(
        "--model", type=Path, default=DEFAULT_MODEL, help=f"pipeline folder (default {DEFAULT_MODEL})"
    )
    p.add_argument(
        "--audio",
        default=None,
        help="song to dance (default: the first data/music/test/*/audio.ogg, from scripts/fetch_music.sh)",
    )
    p.add_argument("--seconds", type=float, default=12.0, help="seconds of the song to dance (default 12)")
    p.add_argument("--steps", default="15,50,60", help="comma-separated step counts (default 15,50,60)")
    p.add_argument(
        "--samplers",
        default="ddim",
        help="comma-separated samplers: ddim, ddpm, dpmsolver, unipc, euler (default ddim: the pipeline's own)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    return p.parse_args(argv)


def _song(arg: str | None) -> str:
    if arg is not None:
        return arg
    found = sorted(glob.glob(str(REPO / "data" / "music" / "test" / "*" / "audio.ogg")))
    if not found:
        raise SystemExit(
            "bench_step_counts: no --audio given and no data/music/test (run scripts/fetch_music.sh)"
        )
    return found[0]


def jitter_row(motion) -> dict[str, float]:
    """Mean joint and root speed (m/s) and the root's p99 per-frame movement (cm) of a dance."""
    joints = motion.joints()  # (T, 24, 3) metres
    step = np.linalg.norm(np.diff(joints, axis=0), axis=-1)  # (T-1, 24) metres per frame
    return {
        "joint_speed_m_s": float(step.mean() * motion.fps),
        "root_speed_m_s": float(step[:, 0].mean() * motion.fps),
        "root_step_p99_cm": float(np.percentile(step[:, 0], 99) * 100),
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    import torch

    from justlmd.models.diffusion import swap_sampler
    from justlmd.pipelines import LMDPipeline

    steps = [int(s) for s in args.steps.split(",") if s.strip()]
    samplers = [s.strip() for s in args.samplers.split(",") if s.strip()]
    song = _song(args.audio)
    pipe = LMDPipeline.from_pretrained(str(args.model))
    pipe.set_progress_bar_config(disable=True)
    own = pipe.scheduler
    rows = []
    for name in samplers:
        pipe.scheduler = own if name == "ddim" else swap_sampler(own, name)
        for n in steps:
            out = pipe(
                song, None, duration=args.seconds, num_inference_steps=n, output_type="smpl",
                generator=torch.Generator().manual_seed(args.seed), beat_snap=False,
            )  # fmt: skip
            rows.append({"sampler": name, "steps": n, **jitter_row(out.motion(0))})
            print(f"  {name} {n} steps: root {rows[-1]['root_speed_m_s']:.3f} m/s", flush=True)
    print(f"\nStep counts ({args.model}; {Path(song).parent.name}, {args.seconds:g} s, beat snap off)")
    print("| sampler | steps | joint speed m/s | root speed m/s | root step p99 cm |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['sampler']} | {r['steps']} | {r['joint_speed_m_s']:.3f} | {r['root_speed_m_s']:.3f} "
            f"| {r['root_step_p99_cm']:.2f} |"
        )
    if args.out:
        from justlmd.lmd_dataset.core.io_utils import atomic_path

        with atomic_path(args.out) as tmp:
            tmp.write_text(json.dumps({"model": str(args.model), "audio": song, "rows": rows}, indent=2))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
