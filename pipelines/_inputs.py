"""Checks shared by ``LMDPipeline``, ``justlmd generate`` and the demo: numbers, devices, warnings.

Every check raises a one-line ``ValueError`` that names the argument (``guidance_scale`` from the
Python API, ``--guidance`` from the command line), so a bad value is refused before any model is
loaded or any step is run. Warnings of the pipeline are :class:`LMDWarning` and point at the
caller's line, not into torch's ``no_grad`` wrapper.
"""

from __future__ import annotations

import logging
import math
import numbers
import os
import sys
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING

from . import defaults

if TYPE_CHECKING:
    import torch

    from justlmd.lmd_dataset.core.lyrics import LyricLine

SUPPORTED_DEVICES = ("cpu", "cuda", "cuda:N", "mps")


class LMDWarning(UserWarning):
    """Something about the inputs a user should know (silent audio, lyrics outside the excerpt)."""


# ------------------------------------------------------------------------------------ numbers


def check_number(
    name: str,
    value,
    *,
    minimum: float | None = None,
    positive: bool = False,
    allow_none: bool = False,
    unit: str = "",
) -> float | None:
    """``value`` as a float; ValueError naming ``name`` unless it is a finite real number
    (not a bool) that is >= ``minimum`` and, with ``positive``, > 0."""
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number{unit}, got {v}")
    if positive and not v > 0:
        raise ValueError(f"{name} must be positive{unit}, got {v:g}")
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum:g}{unit}, got {v:g}")
    return v


INTERVAL_NAMES = ("guidance_start", "guidance_end", "lyrics_guidance_start", "lyrics_guidance_end")


def check_guidance_interval(
    start, end, names: tuple[str, str] = ("guidance_start", "guidance_end")
) -> tuple[float, float]:
    """``(start, end)`` as floats: the guided fraction of the denoising steps, checked
    (``0 <= start < end <= 1``); ValueError naming ``names`` (the argument or flag names) otherwise."""
    start = check_number(names[0], start, minimum=0.0)
    end = check_number(names[1], end, minimum=0.0)
    if not start < end <= 1.0:
        raise ValueError(
            f"{names[0]} and {names[1]} must satisfy 0 <= {names[0]} < {names[1]} <= 1 "
            f"(fractions of the denoising steps), got {start:g} and {end:g}"
        )
    return start, end


def resolve_guidance_intervals(
    start, end, lyrics_start, lyrics_end, names: Sequence[str] = INTERVAL_NAMES
) -> tuple[tuple[float, float], tuple[float, float]]:
    """The music and lyrics guidance intervals, checked (``names``: the four argument, key or flag
    names the errors use). A music end left out (None) is the project's (0 or 1); a lyrics end left
    out is the music interval's."""
    music = check_guidance_interval(
        defaults.GUIDANCE_START if start is None else start,
        defaults.GUIDANCE_END if end is None else end,
        (names[0], names[1]),
    )
    words = check_guidance_interval(
        music[0] if lyrics_start is None else lyrics_start,
        music[1] if lyrics_end is None else lyrics_end,
        (names[2], names[3]),
    )
    return music, words


#: What a model folder's ``sampler_defaults`` (``model_index.json``) may set: the sampler
#: arguments of ``LMDPipeline.__call__`` whose default it replaces.
SAMPLER_DEFAULT_KEYS = (
    "num_inference_steps", "guidance_scale", "lyrics_guidance_scale", "eta",
    "guidance_start", "guidance_end", "lyrics_guidance_start", "lyrics_guidance_end",
)  # fmt: skip
#: The keys a distilled student's ``sampler_defaults`` may set: its guidance is in its weights,
#: but its step count and eta are a choice of sampler (its default otherwise: its distillation record).
STUDENT_SAMPLER_DEFAULT_KEYS = ("num_inference_steps", "eta")


def check_sampler_defaults(value) -> dict | None:
    """A model's own sampler defaults checked: None, or a dict with keys from
    :data:`SAMPLER_DEFAULT_KEYS` and values each argument accepts (an interval given by one end
    is checked with the other's default); ValueError naming ``sampler_defaults`` and the key."""
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ValueError(f"sampler_defaults must be a dict or None, got {type(value).__name__}")
    unknown = sorted(set(value) - set(SAMPLER_DEFAULT_KEYS))
    if unknown:
        raise ValueError(
            f"sampler_defaults: unknown key {unknown[0]!r} (expected some of {', '.join(SAMPLER_DEFAULT_KEYS)})"
        )
    out: dict = {}
    for key, v in value.items():
        name = f"sampler_defaults[{key!r}]"
        if key == "num_inference_steps":
            out[key] = check_whole(name, v)
        else:
            out[key] = check_number(name, v, minimum=0.0 if key == "eta" else None)
    resolve_guidance_intervals(
        *(out.get(k) for k in INTERVAL_NAMES), [f"sampler_defaults[{k!r}]" for k in INTERVAL_NAMES]
    )
    return {k: out[k] for k in SAMPLER_DEFAULT_KEYS if k in out}


def check_whole(name: str, value, *, minimum: int = 1, maximum: int | None = None) -> int:
    """``value`` as an int; ValueError naming ``name`` unless it is a whole number in range."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if isinstance(value, numbers.Real) and math.isfinite(float(value)) and float(value).is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be a whole number >= {minimum}, got {value!r}")
    v = int(value)
    if v < minimum or (maximum is not None and v > maximum):
        rng = f"between {minimum} and {maximum}" if maximum is not None else f">= {minimum}"
        raise ValueError(f"{name} must be {rng}, got {v}")
    return v


# ------------------------------------------------------------------------------------ devices


def resolve_device(device: str | torch.device | None, name: str = "device") -> torch.device:
    """``device`` as a ``torch.device`` this machine can use (None: cpu).

    Raises ValueError naming ``name`` for a string torch cannot parse, a device type the
    pipeline does not support, CUDA on a build or machine without it (and a CUDA index beyond
    the visible GPUs), and MPS where Apple's Metal backend is not available.
    """
    import torch

    if device is None:
        return torch.device("cpu")
    shown = f"{name} {device!s}" if name.startswith("--") else f"{name}={str(device)!r}"
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(f"{shown}: not a device; use one of {', '.join(SUPPORTED_DEVICES)}") from None
    if dev.type == "cpu":
        return dev
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            if torch.version.cuda is None:
                why = f"this PyTorch build ({torch.__version__}) has no CUDA support"
            else:
                why = "no CUDA GPU is visible (torch.cuda.is_available() is False)"
            raise ValueError(f"{shown}: {why}; use cpu (the default)")
        count = torch.cuda.device_count()
        if dev.index is not None and dev.index >= count:
            raise ValueError(f"{shown}: only {count} CUDA device(s) visible (cuda:0 to cuda:{count - 1})")
        return dev
    if dev.type == "mps":
        backend = getattr(torch.backends, "mps", None)
        if backend is None or not backend.is_available():
            raise ValueError(f"{shown}: Apple's Metal (MPS) backend is not available here; use cpu")
        return dev
    raise ValueError(
        f"{shown}: unsupported device type {dev.type!r}; use one of {', '.join(SUPPORTED_DEVICES)}"
    )


def dtype_note(device: torch.device, dtype: torch.dtype | None) -> str | None:
    """What happens with ``dtype`` on ``device``, when a user should hear about it (else None)."""
    import torch

    if dtype == torch.float16 and device.type == "cpu":
        return (
            "float16 on the CPU: the pipeline runs (PyTorch's CPU kernels support it) but is no faster "
            "than float32 there and the dance differs from float32 by rounding; float16 pays off on a GPU"
        )
    return None


class _EmptyFp32ListFilter(logging.Filter):
    """Drops diffusers' "modules ... should be kept in float32: []" warning (an empty list: it
    is printed for every ``to(dtype)`` of a model that keeps nothing in float32)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "should be kept in float32: []" not in record.getMessage()


def quiet_diffusers_dtype_warning() -> None:
    """Install :class:`_EmptyFp32ListFilter` on diffusers' model logger (once)."""
    logger = logging.getLogger("diffusers.models.modeling_utils")
    if not any(isinstance(f, _EmptyFp32ListFilter) for f in logger.filters):
        logger.addFilter(_EmptyFp32ListFilter())


# ------------------------------------------------------------------------------------ warnings

_HERE = os.path.dirname(os.path.abspath(__file__))


def _is_internal(filename: str) -> bool:
    """Whether a frame's file is this package's or torch's (``no_grad`` wraps ``__call__``)."""
    path = os.path.abspath(filename)
    if path.startswith(_HERE + os.sep):
        return True
    torch_mod = sys.modules.get("torch")
    torch_dir = os.path.dirname(os.path.abspath(torch_mod.__file__)) if torch_mod else None
    return bool(torch_dir) and path.startswith(torch_dir + os.sep)


def warn(message: str) -> None:
    """An :class:`LMDWarning` attributed to the first caller outside ``pipelines/`` and torch."""
    frame = sys._getframe(1)
    level = 2  # stacklevel 2 is the frame that called warn()
    while frame is not None and _is_internal(frame.f_code.co_filename):
        frame = frame.f_back
        level += 1
    warnings.warn(message, LMDWarning, stacklevel=level)


# ------------------------------------------------------------------------------------ lyrics


def check_lyric_times(lines: Sequence[LyricLine], audio_seconds: float, source: str = "") -> None:
    """ValueError naming the line (and ``source``) when a lyric line starts before 0 s or at or
    after the end of the audio."""
    where = f"{source}: " if source else ""
    for i, ln in enumerate(lines, 1):
        if ln.start < 0:
            raise ValueError(
                f"{where}lyric line {i} starts at a negative time ({ln.start:.3f} s): {ln.text!r}"
            )
        if ln.start >= audio_seconds:
            raise ValueError(
                f"{where}lyric line {i} starts at {ln.start:.3f} s, beyond the end of the audio "
                f"({audio_seconds:.2f} s): {ln.text!r}"
            )


def lyrics_source(lyrics) -> str:
    """How to name ``lyrics`` in a message: its path when it is a file, else "the lyrics"."""
    if isinstance(lyrics, os.PathLike) or (isinstance(lyrics, str) and "\n" not in lyrics):
        try:
            if os.path.isfile(lyrics):
                return str(lyrics)
        except (OSError, ValueError):  # a long one-line string is not a path
            pass
    return "the lyrics"


def lyrics_coverage_warning(
    lines: Sequence[LyricLine], start: float, end: float, source: str = "the lyrics"
) -> str | None:
    """A warning when lyrics were given but none of their lines is sung in ``[start, end)``
    seconds: how many lines fell outside and where the sung part is. None when some line is in."""
    lines = [ln for ln in lines if ln.text.strip()]
    if not lines:
        verb = "hold" if source == "the lyrics" else "holds"
        return f"{source} {verb} no lyric lines: the dance follows the music only"
    if any(ln.end > start and ln.start < end for ln in lines):
        return None
    first, last = min(ln.start for ln in lines), max(ln.end for ln in lines)
    n = len(lines)
    of = "" if source == "the lyrics" else f" of {source}"
    return (
        f"none of the {n} lyric line{'s' * (n != 1)}{of} is sung in the excerpt "
        f"{start:.2f}-{end:.2f} s (the lyrics are sung from {first:.2f} to {last:.2f} s): "
        "the dance follows the music only; move the start or check the lyrics' time stamps"
    )
