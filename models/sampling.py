"""Classifier-free-guided x0 prediction and a full-sequence sampling loop.

Guidance (two conditions, two learned null conditions in the denoiser)::

    x0 = x_u + g * (x_full - x_u) + g_l * (x_full - x_music)

* ``x_full``  - music and lyrics given,
* ``x_music`` - music given, lyrics dropped (the model's null-lyrics condition),
* ``x_u``     - both dropped (unconditional),
* ``g`` = ``guidance_scale`` (EDGE uses 2): 1 = plain conditional, 0 = unconditional, > 1 pushes
  away from the unconditional prediction toward the full condition;
* ``g_l`` = ``lyrics_guidance_scale``: an extra push along the direction that lyrics add on top
  of music alone (0 = none).

Only the rows a setting needs are evaluated, all in one batched forward pass: ``g = 1, g_l = 0``
costs one row per sample, ``g != 1`` adds the unconditional row, ``g_l != 0`` the music-only row.
Rows whose conditions coincide (e.g. no lyrics given: full == music-only) are evaluated once.

The conditions do not change between diffusion steps, so :func:`prepare_guidance` expands the
rows and runs the denoiser's condition encoder once (``LMDDenoiser.encode_condition``), and
:func:`predict_x0_guided` reuses that at every step; :func:`predict_x0` does both per call.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import torch
from diffusers.utils.torch_utils import randn_tensor

from .denoiser import ConditionCache
from .diffusion import scheduler_step

__all__ = ["Conditioning", "GuidedCondition", "predict_x0", "predict_x0_guided", "prepare_guidance", "sample"]


@dataclass
class Conditioning:
    """Frame-aligned conditions of a batch (all on one 30 fps timeline of ``T`` frames).

    Attributes:
        music: ``(B, T, 35)`` music features, or None (no music: the null music condition).
        lyrics: ``(B, T, Dl)`` embedding of the lyric line active at each frame (zeros where none),
            or None (no lyrics: the null lyrics condition, i.e. music-only generation).
        lyrics_active: ``(B, T)`` bool, True where a line is active; None = where ``lyrics`` != 0.
        padding_mask: ``(B, T)`` bool, True = valid frame; None = all valid.
    """

    music: torch.Tensor | None = None
    lyrics: torch.Tensor | None = None
    lyrics_active: torch.Tensor | None = None
    padding_mask: torch.Tensor | None = None

    def _tensors(self) -> list[torch.Tensor]:
        return [x for x in (self.music, self.lyrics, self.lyrics_active, self.padding_mask) if x is not None]

    @property
    def batch_size(self) -> int | None:
        """B, or None when no condition tensor is set."""
        ts = self._tensors()
        return ts[0].shape[0] if ts else None

    @property
    def num_frames(self) -> int | None:
        """T, or None when no condition tensor is set."""
        ts = self._tensors()
        return ts[0].shape[1] if ts else None

    def validate(self, batch: int, frames: int) -> None:
        """Raise ValueError unless every tensor is ``(batch, frames, ...)``."""
        for name in ("music", "lyrics", "lyrics_active", "padding_mask"):
            x = getattr(self, name)
            if x is not None and tuple(x.shape[:2]) != (batch, frames):
                raise ValueError(
                    f"Conditioning.{name} must start with (B, T) = ({batch}, {frames}), got {tuple(x.shape)}"
                )

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> Conditioning:
        """Move to ``device``; cast the float tensors (music, lyrics) to ``dtype``; masks stay bool."""

        def mv(x: torch.Tensor | None, cast: bool) -> torch.Tensor | None:
            if x is None:
                return None
            return x.to(device=device, dtype=dtype if cast and dtype is not None else x.dtype)

        return Conditioning(
            mv(self.music, True),
            mv(self.lyrics, True),
            mv(self.lyrics_active, False),
            mv(self.padding_mask, False),
        )

    def slice_frames(self, start: int, end: int) -> Conditioning:
        """Frames ``[start, end)`` of every tensor (for windowed long-form sampling)."""
        return Conditioning(
            *(
                None if x is None else x[:, start:end]
                for x in (self.music, self.lyrics, self.lyrics_active, self.padding_mask)
            )
        )

    def repeat(self, n: int) -> Conditioning:
        """Stack ``n`` copies along the batch: ``[c, c, ..., c]`` (``torch.cat``, not interleave)."""
        return Conditioning(
            *(
                None if x is None else torch.cat([x] * n, dim=0)
                for x in (self.music, self.lyrics, self.lyrics_active, self.padding_mask)
            )
        )


def _rows_needed(cond: Conditioning, g: float, g_l: float) -> dict[str, tuple[bool, bool]]:
    """Guidance row name -> effective (drop_music, drop_lyrics) for the rows the weights use."""
    no_music, no_lyrics = cond.music is None, cond.lyrics is None
    rows: dict[str, tuple[bool, bool]] = {}
    if g != 0.0 or g_l != 0.0:
        rows["full"] = (no_music, no_lyrics)
    if g_l != 0.0:
        rows["music"] = (no_music, True)
    if g != 1.0:
        rows["uncond"] = (True, True)
    if not rows:  # g = 0 and g_l = 0: unconditional only
        rows["uncond"] = (True, True)
    return rows


@dataclass
class GuidedCondition:
    """The guidance rows of a batch, expanded and encoded once for a whole sampling run.

    Built by :func:`prepare_guidance`; consumed by :func:`predict_x0_guided` at every step. The
    denoiser sees ``k * B`` rows: ``k`` blocks of the ``B`` samples, block ``j`` under the
    condition ``flags[j]``.

    Attributes:
        batch_size: ``B``, samples per block.
        num_frames: ``T``, frames (30 fps).
        guidance_scale: ``g``.
        lyrics_guidance_scale: ``g_l``.
        flags: the ``k`` distinct ``(drop_music, drop_lyrics)`` conditions, in block order.
        rows: guidance row (``"full"``, ``"music"``, ``"uncond"``) -> index into ``flags`` (rows
            whose conditions coincide share a block).
        cache: :class:`~justlmd.models.denoiser.ConditionCache` of the ``k * B`` rows, or None for a
            denoiser without ``encode_condition`` (it then gets ``expanded`` and the drop flags).
        expanded: the ``k * B``-row :class:`Conditioning` when ``cache`` is None; else None (the
            cache holds all a step needs, so the expanded inputs are not kept alive).
        drop_music: ``(k * B,)`` bool.
        drop_lyrics: ``(k * B,)`` bool.
    """

    batch_size: int
    num_frames: int
    guidance_scale: float
    lyrics_guidance_scale: float
    flags: list[tuple[bool, bool]]
    rows: dict[str, int]
    cache: ConditionCache | None
    expanded: Conditioning | None
    drop_music: torch.Tensor
    drop_lyrics: torch.Tensor

    @property
    def num_blocks(self) -> int:
        """``k``: forward rows per sample."""
        return len(self.flags)


@torch.no_grad()
def prepare_guidance(
    denoiser: torch.nn.Module,
    cond: Conditioning,
    guidance_scale: float = 1.0,
    lyrics_guidance_scale: float = 0.0,
    *,
    batch_size: int | None = None,
    num_frames: int | None = None,
    precompute_kv: bool = True,
) -> GuidedCondition:
    """Expand ``cond`` into the guidance rows ``(g, g_l)`` needs and encode them once.

    Only the rows the weights use are kept, and rows with identical effective conditions are
    merged (module docstring). With an :class:`~justlmd.models.denoiser.LMDDenoiser` the condition
    encoder runs here, once, instead of at every diffusion step.

    Args:
        denoiser: the x0 model; its ``encode_condition`` is used when it has one.
        cond: the batch's :class:`Conditioning` ``(B, T, ...)``.
        guidance_scale: g.
        lyrics_guidance_scale: g_l.
        batch_size, num_frames: ``B`` and ``T`` when ``cond`` holds no tensor (else checked
            against it).
        precompute_kv: also cache the cross-attention keys/values (faster steps, more memory;
            see ``LMDDenoiser.encode_condition``).

    Returns:
        a :class:`GuidedCondition` for :func:`predict_x0_guided`.
    """
    b = batch_size if batch_size is not None else cond.batch_size
    n = num_frames if num_frames is not None else cond.num_frames
    if b is None or n is None:
        raise ValueError("prepare_guidance needs batch_size and num_frames when cond holds no tensor")
    b, n = int(b), int(n)
    cond.validate(b, n)
    g, g_l = float(guidance_scale), float(lyrics_guidance_scale)
    rows = _rows_needed(cond, g, g_l)
    flags: list[tuple[bool, bool]] = list(dict.fromkeys(rows.values()))
    k = len(flags)
    device = next((x.device for x in cond._tensors()), None)
    if device is None:
        param = next(denoiser.parameters(), None)
        device = param.device if param is not None else torch.device("cpu")
    drop_music = torch.cat([torch.full((b,), dm, dtype=torch.bool, device=device) for dm, _ in flags])
    drop_lyrics = torch.cat([torch.full((b,), dl, dtype=torch.bool, device=device) for _, dl in flags])
    expanded = cond.repeat(k)
    cache = None
    encode = getattr(denoiser, "encode_condition", None)
    if callable(encode):
        cache = encode(
            expanded.music,
            expanded.lyrics,
            expanded.lyrics_active,
            expanded.padding_mask,
            drop_music,
            drop_lyrics,
            batch_size=k * b,
            num_frames=n,
            precompute_kv=precompute_kv,
        )
    return GuidedCondition(
        batch_size=b,
        num_frames=n,
        guidance_scale=g,
        lyrics_guidance_scale=g_l,
        flags=flags,
        rows={name: flags.index(f) for name, f in rows.items()},
        cache=cache,
        expanded=expanded if cache is None else None,
        drop_music=drop_music,
        drop_lyrics=drop_lyrics,
    )


@torch.no_grad()
def predict_x0_guided(
    denoiser: torch.nn.Module,
    x_t: torch.Tensor,
    t: torch.Tensor | float | int,
    guided: GuidedCondition,
) -> torch.Tensor:
    """Guided clean-motion prediction from prepared guidance rows, in one batched forward pass.

    ``x0 = x_u + g (x_full - x_u) + g_l (x_full - x_music)`` (module docstring), with ``g`` and
    ``g_l`` those given to :func:`prepare_guidance`.

    Args:
        denoiser: the model ``guided`` was prepared with.
        x_t: ``(B, T, C)`` model input (already through the scheduler's ``scale_model_input``).
        t: scalar or ``(B,)`` time step.
        guided: from :func:`prepare_guidance` for this ``(B, T)``.

    Returns:
        ``(B, T, C)`` float32 guided x0 (computed under ``torch.no_grad``: an inference helper).
    """
    if x_t.ndim != 3:
        raise ValueError(f"x_t must be (B, T, C), got {tuple(x_t.shape)}")
    b, n, _ = x_t.shape
    if (b, n) != (guided.batch_size, guided.num_frames):
        raise ValueError(
            f"x_t is (B, T) = ({b}, {n}) but the guidance was prepared for "
            f"({guided.batch_size}, {guided.num_frames})"
        )
    k = guided.num_blocks
    t = torch.as_tensor(t, device=x_t.device)
    t = t.expand(b) if t.ndim == 0 else t
    if t.shape != (b,):
        raise ValueError(f"t must be a scalar or (B,) = ({b},), got {tuple(t.shape)}")

    x_in, t_in = torch.cat([x_t] * k, dim=0), torch.cat([t] * k, dim=0)
    if guided.cache is not None:
        out = denoiser(x_in, t_in, condition_cache=guided.cache)
    else:
        c = guided.expanded
        out = denoiser(
            x_in,
            t_in,
            music=c.music,
            lyrics=c.lyrics,
            lyrics_active=c.lyrics_active,
            padding_mask=c.padding_mask,
            drop_music=guided.drop_music,
            drop_lyrics=guided.drop_lyrics,
        )
    pred = out.sample if hasattr(out, "sample") else out[0]
    chunks = pred.float().chunk(k, dim=0)
    x = {name: chunks[j] for name, j in guided.rows.items()}

    g, g_l = guided.guidance_scale, guided.lyrics_guidance_scale
    if "uncond" in x:
        # g = 0 leaves the unconditional prediction (the "full" row is then not evaluated).
        result = x["uncond"] + g * (x["full"] - x["uncond"]) if g != 0.0 else x["uncond"]
    else:  # g == 1: x_u + 1 * (x_full - x_u) = x_full, no unconditional row needed
        result = x["full"]
    if g_l != 0.0:
        result = result + g_l * (x["full"] - x["music"])
    return result


@torch.no_grad()
def predict_x0(
    denoiser: torch.nn.Module,
    x_t: torch.Tensor,
    t: torch.Tensor | float | int,
    cond: Conditioning,
    guidance_scale: float = 1.0,
    lyrics_guidance_scale: float = 0.0,
) -> torch.Tensor:
    """Guided clean-motion prediction in one batched forward pass (conditions encoded each call).

    ``x0 = x_u + g (x_full - x_u) + g_l (x_full - x_music)`` with ``g = guidance_scale`` and
    ``g_l = lyrics_guidance_scale`` (module docstring). ``g = 1, g_l = 0`` is the plain
    conditional prediction; ``g = 0, g_l = 0`` the unconditional one. Equivalent to
    ``predict_x0_guided(denoiser, x_t, t, prepare_guidance(denoiser, cond, g, g_l))``; when the
    conditions stay the same over many steps, prepare them once instead.

    Args:
        denoiser: an :class:`~justlmd.models.denoiser.LMDDenoiser` (or anything with its forward).
        x_t: ``(B, T, C)`` model input (already through the scheduler's ``scale_model_input``).
        t: scalar or ``(B,)`` time step.
        cond: the batch's :class:`Conditioning`.
        guidance_scale: g.
        lyrics_guidance_scale: g_l.

    Returns:
        ``(B, T, C)`` float32 guided x0 (computed under ``torch.no_grad``: an inference helper).
    """
    if x_t.ndim != 3:
        raise ValueError(f"x_t must be (B, T, C), got {tuple(x_t.shape)}")
    b, n, _ = x_t.shape
    guided = prepare_guidance(
        denoiser, cond, guidance_scale, lyrics_guidance_scale, batch_size=b, num_frames=n
    )
    return predict_x0_guided(denoiser, x_t, t, guided)


def step_kwargs(scheduler, generator, eta: float) -> dict:
    """The keywords ``scheduler.step`` takes of ``generator`` and ``eta`` (DDIM and DDPM take a
    generator, DDIM an eta; the others neither)."""
    params = inspect.signature(scheduler.step).parameters
    kw: dict = {}
    if "generator" in params:
        kw["generator"] = generator
    if "eta" in params:
        kw["eta"] = eta
    return kw


@torch.no_grad()
def sample(
    denoiser: torch.nn.Module,
    scheduler,
    shape: tuple[int, int, int],
    cond: Conditioning,
    num_inference_steps: int = 50,
    generator: torch.Generator | list[torch.Generator] | None = None,
    guidance_scale: float = 1.0,
    lyrics_guidance_scale: float = 0.0,
    *,
    eta: float = 1.0,
    latents: torch.Tensor | None = None,
    step_hook: Callable[[int, torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    callback: Callable[[int, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor | None] | None = None,
    progress_bar: Callable[[Iterable], Iterable] | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Denoise a full sequence from noise with any scheduler of :func:`justlmd.models.diffusion.make_scheduler`.

    The guidance rows are prepared (and the conditions encoded) once,
    ``guided = prepare_guidance(denoiser, cond, g, g_l)``; then per step ``i`` with time step ``t``::

        x0 = predict_x0_guided(denoiser, scheduler.scale_model_input(x, t), t, guided)
        x0 = step_hook(i, t, x0)                  # optional: e.g. make window overlaps agree
        x  = scheduler.step(x0, t, x, ...).prev_sample
        x  = callback(i, t, x, x0) or x           # optional: inspect / replace the latents

    Args:
        denoiser: the x0-predicting model (its dtype/device decide the forward pass).
        scheduler: a diffusers scheduler with ``prediction_type="sample"``.
        shape: ``(B, T, C)`` of the motion to generate.
        cond: conditions, ``(B, T, ...)``.
        num_inference_steps: scheduler steps (50 as in EDGE).
        generator: torch generator (or one per sample) for the initial noise and stochastic steps.
        guidance_scale, lyrics_guidance_scale: see :func:`predict_x0`.
        eta: DDIM noise (1 = EDGE's setting); ignored by schedulers without ``eta``.
        latents: optional initial noise ``shape`` (unit variance; scaled by ``init_noise_sigma``).
        step_hook: ``(i, t, x0_pred (B, T, C) float32) -> x0_pred`` applied before the step.
        callback: ``(i, t, latents, x0_pred) -> new latents or None``, after the step.
        progress_bar: wraps the time-step iterable (e.g. ``pipeline.progress_bar``).
        device: where latents live; defaults to the denoiser's device.

    Returns:
        ``(B, T, C)`` float32 generated motion in normalised feature space (padded frames, if
        any, are whatever the sampler made of them: mask them downstream).
    """
    if len(shape) != 3:
        raise ValueError(f"shape must be (B, T, C), got {tuple(shape)}")
    if num_inference_steps < 1:
        raise ValueError(f"num_inference_steps must be >= 1, got {num_inference_steps}")
    prediction_type = getattr(scheduler.config, "prediction_type", None)
    if prediction_type != "sample":
        raise ValueError(
            f"scheduler must be configured with prediction_type='sample' (the denoiser predicts x0), "
            f"got {prediction_type!r}; build it with justlmd.models.diffusion.make_scheduler"
        )
    b, n, _ = shape
    cond.validate(b, n)
    if device is None:
        device = next(denoiser.parameters()).device
    device = torch.device(device)
    model_dtype = next(denoiser.parameters()).dtype
    cond = cond.to(device, model_dtype)

    scheduler.set_timesteps(num_inference_steps, device=device)
    # Latents stay float32 whatever the model dtype: Euler's initial sigma is ~2e4.
    if latents is None:
        latents = randn_tensor(tuple(shape), generator=generator, device=device, dtype=torch.float32)
    elif tuple(latents.shape) != tuple(shape):
        raise ValueError(f"latents must have shape {tuple(shape)}, got {tuple(latents.shape)}")
    x = latents.to(device=device, dtype=torch.float32) * scheduler.init_noise_sigma
    step_kw = step_kwargs(scheduler, generator, eta)

    # The conditions do not change between steps: expand and encode them once.
    guided = prepare_guidance(
        denoiser, cond, guidance_scale, lyrics_guidance_scale, batch_size=b, num_frames=n
    )

    def checked_hook(i, t, x0):
        x0 = step_hook(i, t, x0)
        if x0 is None or tuple(x0.shape) != tuple(shape):
            raise ValueError(f"step_hook must return an x0 tensor of shape {tuple(shape)}")
        return x0.float()

    def after_step(i, t, x, x0):
        new = callback(i, t, x, x0)
        return x if new is None else new.float()

    timesteps = scheduler.timesteps
    x, _ = denoising_loop(
        scheduler,
        x,
        lambda model_in, t: predict_x0_guided(denoiser, model_in.to(model_dtype), t, guided),
        step_kw,
        timesteps=progress_bar(timesteps) if progress_bar is not None else timesteps,
        step_hook=checked_hook if step_hook is not None else None,
        after_step=after_step if callback is not None else None,
    )
    return x


def denoising_loop(
    scheduler,
    latents: torch.Tensor,
    predict: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    step_kw: dict,
    *,
    timesteps: Iterable | None = None,
    step_hook: Callable[[int, torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    after_step: Callable[[int, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    skip: Callable[[], bool] | None = None,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The one denoising loop of the project (:func:`sample` and ``LMDPipeline``): per time step
    ``t`` (of ``timesteps``, default ``scheduler.timesteps``, already set)::

        x0 = predict(scheduler.scale_model_input(x, t), t)   # the x0 prediction (guided, windowed, ...)
        x0 = step_hook(i, t, x0)                              # optional (inpainting, agreement)
        x  = scheduler_step(scheduler, x0, t, x, **step_kw)   # float32
        x  = after_step(i, t, x, x0)                          # optional (callbacks)

    A step for which ``skip()`` is true is passed over (a pipeline's ``interrupt``). Returns the
    last latent and the last x0 prediction (None when no step ran)."""
    x, last_x0 = latents, None
    for i, t in enumerate(scheduler.timesteps if timesteps is None else timesteps):
        if skip is not None and skip():
            continue
        x0 = predict(scheduler.scale_model_input(x, t), t)
        if step_hook is not None:
            x0 = step_hook(i, t, x0)
        x = scheduler_step(scheduler, x0, t, x, **step_kw).float()
        last_x0 = x0
        if after_step is not None:
            x = after_step(i, t, x, x0)
    return x, last_x0
