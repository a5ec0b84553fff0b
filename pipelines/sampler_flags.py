"""The sampler flags of the command lines that run a pipeline (``justlmd generate``, ``justlmd
evaluate``): steps, the two guidance scales and their intervals, each None by default = the
model's own (``LMDPipeline.sampler_settings``)."""

from __future__ import annotations

import argparse

from ._inputs import INTERVAL_NAMES, resolve_guidance_intervals


def add_sampler_arguments(p: argparse.ArgumentParser) -> None:
    """The sampler flags: steps, the two guidance scales and their intervals (each None = the
    model's own default, ``LMDPipeline.sampler_settings``)."""
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help="inference steps (default: the model's own: 50, or a distilled model's)",
    )
    p.add_argument(
        "--guidance",
        type=float,
        default=None,
        help="guidance scale (default: the model's own, else 2; a distilled model's is built in)",
    )
    p.add_argument(
        "--lyrics-guidance",
        type=float,
        default=None,
        help="extra lyrics guidance (default: the model's own, else 1; built into a distilled model)",
    )
    p.add_argument(
        "--guidance-start",
        type=float,
        default=None,
        help="guide only from this fraction of the steps on (default: the model's own, else 0: from the "
        "first; guidance_start of the pipeline; not for a distilled model)",
    )
    p.add_argument(
        "--guidance-end",
        type=float,
        default=None,
        help="guide only up to this fraction of the steps (default: the model's own, else 1: to the last)",
    )
    p.add_argument(
        "--lyrics-guidance-start",
        type=float,
        default=None,
        help="the same as --guidance-start for the lyrics guidance alone (default: --guidance-start)",
    )
    p.add_argument(
        "--lyrics-guidance-end",
        type=float,
        default=None,
        help="the same as --guidance-end for the lyrics guidance alone (default: --guidance-end)",
    )


def check_interval_flags(args: argparse.Namespace) -> dict[str, float | None]:
    """The four interval flags, checked before the model loads (an end left out is checked at
    the project's default, 0 or 1; the lyrics interval at the music one's), as keyword arguments
    of ``sampler_settings`` (None: the model's default)."""
    given = {name: getattr(args, name, None) for name in INTERVAL_NAMES}
    resolve_guidance_intervals(*given.values(), [f"--{n.replace('_', '-')}" for n in INTERVAL_NAMES])
    return given


def resolve_sampler_flags(pipe, model: str, steps, guidance, lyrics_guidance, intervals: dict) -> dict:
    """``pipe.sampler_settings`` for the flags' values, the error of an interval that only the
    model's own default end makes empty (flags that passed :func:`check_interval_flags`) naming
    the flags and the model (``model``: its path, as the user named it)."""
    try:
        return pipe.sampler_settings(steps, guidance, lyrics_guidance, **intervals)
    except ValueError as e:
        raise ValueError(
            f"{e} (the --guidance-start/--guidance-end flags with {model}'s sampler_defaults)"
        ) from None
