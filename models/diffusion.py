"""Diffusion schedulers for the x0-predicting denoiser (DESIGN.md §5: 1000 steps, cosine betas).

Every scheduler here runs with ``prediction_type="sample"``: the model output *is* the predicted
clean motion x0, which the schedulers consume directly. Checked in the diffusers 0.43 source:
DDPM, DDIM, DPMSolverMultistep, UniPCMultistep and EulerDiscrete all implement the ``"sample"``
branch (Euler as ``pred_original_sample = model_output``), so no x0 -> epsilon conversion is
needed, and all of them work on ``(B, T, C)`` tensors (tested in ``tests/test_denoiser.py``).

The schedulers differ in how they parameterise the noisy sample:

* DDPM / DDIM / DPMSolver / UniPC keep the variance-preserving (VP) sample
  ``x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps`` and ``scale_model_input`` is the identity.
* Euler works in the variance-exploding space ``x = x0 + sigma eps`` with
  ``sigma = sqrt((1 - abar) / abar)``; its ``scale_model_input`` divides by ``sqrt(sigma^2 + 1)``,
  which turns that back into exactly the VP sample above, and ``init_noise_sigma`` is sigma_max
  (~2e4 for the capped cosine schedule; keep the latents in float32).

So the denoiser always sees the VP sample and a time step in ``[0, 1000)``, whichever scheduler
samples. Training must therefore noise with the VP formula: use :func:`add_noise` (not
``EulerDiscreteScheduler.add_noise``, which returns the VE sample).

Time steps are spaced ``"trailing"`` by default, so sampling starts at t = 999 (pure noise), as in
EDGE's DDIM; override with ``make_scheduler(name, timestep_spacing=...)``.
"""

from __future__ import annotations

from typing import Any

import torch
from diffusers import (
    DDIMScheduler,
    DDPMScheduler,
    DPMSolverMultistepScheduler,
    EulerDiscreteScheduler,
    LCMScheduler,
    UniPCMultistepScheduler,
)
from diffusers.schedulers.scheduling_utils import SchedulerMixin

__all__ = ["SCHEDULERS", "add_noise", "make_scheduler", "min_snr_weights", "scheduler_step", "swap_sampler"]

SCHEDULERS: dict[str, type[SchedulerMixin]] = {
    "ddpm": DDPMScheduler,
    "ddim": DDIMScheduler,
    "dpmsolver": DPMSolverMultistepScheduler,
    "unipc": UniPCMultistepScheduler,
    "euler": EulerDiscreteScheduler,
    "lcm": LCMScheduler,
}

# Per-scheduler settings on top of the common ones. Each key is a real ``__init__`` argument of
# that class in diffusers 0.43 (unknown keys would only be warned about, so be explicit).
_SPECIFIC: dict[str, dict[str, Any]] = {
    # clip_sample defaults to True, which would clamp x0 to [-1, 1]: the normaliser maps the
    # *training* range to [-1, 1], but unseen motion may legitimately exceed it.
    "ddpm": dict(clip_sample=False, thresholding=False, variance_type="fixed_small"),
    "ddim": dict(clip_sample=False, thresholding=False, set_alpha_to_one=True),
    "dpmsolver": dict(thresholding=False, algorithm_type="dpmsolver++", solver_order=2),
    "unipc": dict(thresholding=False, predict_x0=True, solver_order=2),
    "euler": dict(),
    # Multistep consistency sampling for a distilled student (justlmd.pipelines.distillation): its grid is
    # the 50-step trailing grid 999, 979, ..., 19 the student was distilled on; the boundary
    # scalings (c_skip, c_out at timestep_scaling 10) are those the distillation trains with.
    "lcm": dict(
        clip_sample=False,
        thresholding=False,
        set_alpha_to_one=True,
        original_inference_steps=50,
        timestep_scaling=10.0,
    ),
}


def make_scheduler(name: str = "ddim", num_train_timesteps: int = 1000, **kw: Any) -> SchedulerMixin:
    """A diffusers scheduler configured for the x0-predicting denoiser.

    Args:
        name: ``"ddpm"``, ``"ddim"``, ``"dpmsolver"`` (DPMSolverMultistepScheduler, dpmsolver++),
            ``"lcm"`` (LCMScheduler, for distilled students),
            ``"unipc"`` or ``"euler"`` (EulerDiscreteScheduler). Case-insensitive.
        num_train_timesteps: diffusion steps the model is trained with (1000).
        **kw: further scheduler config (overrides the defaults here), e.g. ``timestep_spacing``.

    Returns:
        A scheduler with ``prediction_type="sample"``, ``beta_schedule="squaredcos_cap_v2"``
        (cosine), no clipping/thresholding and ``timestep_spacing="trailing"``. Swap schedulers of a
        pipeline with ``OtherScheduler.from_config(scheduler.config)``; keep ``prediction_type``.
    """
    key = name.lower().strip()
    if key not in SCHEDULERS:
        raise ValueError(f"unknown scheduler {name!r}; choose one of {sorted(SCHEDULERS)}")
    if num_train_timesteps < 2:
        raise ValueError(f"num_train_timesteps must be >= 2, got {num_train_timesteps}")
    config: dict[str, Any] = dict(
        num_train_timesteps=num_train_timesteps,
        beta_schedule="squaredcos_cap_v2",
        prediction_type="sample",
        timestep_spacing="trailing",
    )
    config.update(_SPECIFIC[key])
    config.update(kw)
    if config["prediction_type"] != "sample":
        raise ValueError(
            f"the denoiser predicts x0, so prediction_type must be 'sample', got {config['prediction_type']!r}"
        )
    return SCHEDULERS[key](**config)


def swap_sampler(scheduler: SchedulerMixin, name: str) -> SchedulerMixin:
    """A ``name`` scheduler (:data:`SCHEDULERS`) with ``scheduler``'s **noise schedule** (number of
    training steps, beta schedule and range, trained betas): only the sampler changes, never the
    noise levels the model was trained on. The one place the CLI, the demo and evaluation swap."""
    cfg = scheduler.config
    keys = ("num_train_timesteps", "beta_schedule", "beta_start", "beta_end", "trained_betas")
    return make_scheduler(name, **{k: cfg[k] for k in keys if k in cfg})


def add_noise(
    scheduler: SchedulerMixin, x0: torch.Tensor, noise: torch.Tensor, timesteps: torch.Tensor
) -> torch.Tensor:
    """Variance-preserving forward diffusion ``x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise``.

    The input the denoiser is trained on, for any scheduler of :func:`make_scheduler` (they share
    ``alphas_cumprod``). Training loop::

        t = torch.randint(0, scheduler.config.num_train_timesteps, (B,))
        x_t = add_noise(scheduler, x0, torch.randn_like(x0), t)
        x0_pred = denoiser(x_t, t, music, lyrics, ...).sample

    Args:
        scheduler: any scheduler with ``alphas_cumprod`` (all five here).
        x0: ``(B, ...)`` clean normalised motion.
        noise: same shape as ``x0``, standard normal.
        timesteps: ``(B,)`` integer steps in ``[0, num_train_timesteps)``.
    """
    if noise.shape != x0.shape:
        raise ValueError(f"noise shape {tuple(noise.shape)} != x0 shape {tuple(x0.shape)}")
    timesteps = torch.as_tensor(timesteps, device=x0.device).long()
    if timesteps.ndim == 0:
        timesteps = timesteps.expand(x0.shape[0])
    if timesteps.shape != (x0.shape[0],):
        raise ValueError(f"timesteps must be (B,) = ({x0.shape[0]},), got {tuple(timesteps.shape)}")
    n = scheduler.config.num_train_timesteps
    if bool((timesteps < 0).any()) or bool((timesteps >= n).any()):
        raise ValueError(
            f"timesteps must lie in [0, {n}), got min {int(timesteps.min())} max {int(timesteps.max())}"
        )
    abar = scheduler.alphas_cumprod.to(device=x0.device, dtype=torch.float32)[timesteps]
    shape = (-1,) + (1,) * (x0.ndim - 1)
    a = abar.sqrt().view(shape)
    s = (1.0 - abar).sqrt().view(shape)
    return (a * x0.float() + s * noise.float()).to(x0.dtype)


def min_snr_weights(scheduler: SchedulerMixin, timesteps: torch.Tensor, gamma: float = 5.0) -> torch.Tensor:
    """Min-SNR-gamma loss weights for an x0-predicting denoiser: ``min(SNR_t, gamma)``, divided by
    their mean over all training timesteps so the loss keeps its uniform-weighting scale.

    ``SNR_t = abar_t / (1 - abar_t)``. An x0 loss weighs every timestep alike, so the noisiest ones,
    where the best prediction is the mean dance and the error stays large, dominate the gradient;
    capping the weight at ``gamma`` and scaling it with the SNR below moves the training signal to
    the noise levels where the details of the motion are decided (Hang et al., "Efficient
    Diffusion Training via Min-SNR Weighting Strategy", ICCV 2023).

    Args:
        scheduler: any scheduler with ``alphas_cumprod``.
        timesteps: ``(B,)`` integer training timesteps.
        gamma: the cap (> 0); the paper's default is 5.

    Returns:
        ``(B,)`` float32 weights, mean 1 over a uniform draw of timesteps.
    """
    if not gamma > 0:
        raise ValueError(f"min-SNR gamma must be > 0, got {gamma}")
    abar = scheduler.alphas_cumprod.double()
    snr = abar / (1.0 - abar).clamp_min(1e-12)
    weights = snr.clamp(max=gamma)
    weights = weights / weights.mean()
    return weights[timesteps.long().cpu()].float().to(timesteps.device)


def _ddim_last_step_misses_the_end(scheduler: SchedulerMixin, t) -> bool:
    """Whether ``t`` is the last time of a DDIM grid whose step diffusers takes to time 0 instead of
    past the end. ``DDIMScheduler.step`` puts the previous time at ``t - T // N``; on a trailing grid
    whose ``N`` does not divide ``T`` the last time is ``round(T / N) - 1``, which is ``T // N`` for
    6, 7, 11, 13, 15 or 60 steps (of 1000; not 80, where numpy rounds 12.5 down): the step then
    lands on ``alphas_cumprod[0]`` and leaves its noise, ``sqrt(1 - alphas_cumprod[0])`` = 0.6 % of
    the feature scale, in the output: a jitter of ~1.5 m/s of root speed at 30 fps (measured; 50
    steps: 0.3 m/s). Only with ``set_alpha_to_one`` is the end of the chain elsewhere (x0 itself);
    without it the end *is* ``alphas_cumprod[0]`` and diffusers' step is right."""
    if not isinstance(scheduler, DDIMScheduler) or not scheduler.num_inference_steps:
        return False
    if float(scheduler.final_alpha_cumprod) != 1.0:
        return False
    last = int(scheduler.timesteps[-1])
    return (
        int(t) == last and last - scheduler.config.num_train_timesteps // scheduler.num_inference_steps >= 0
    )


def scheduler_step(scheduler: SchedulerMixin, x0: torch.Tensor, t, latents: torch.Tensor, **step_kwargs):
    """``scheduler.step(x0, t, latents, **step_kwargs).prev_sample``, safe at DDIM's boundaries.

    DDIM's last step goes to the end of the chain whatever the step count (diffusers' own step
    stops at time 0 for some counts, see :func:`_ddim_last_step_misses_the_end`); for the others
    it is diffusers' step, which gives exactly the same numbers (``x0`` at the end).

    With ``eta = 1`` the first DDIM step from pure noise computes ``sqrt(1 - abar_prev - sigma^2)``
    with ``sigma^2 = 1 - abar_prev`` in exact arithmetic; float32 rounding makes it the square root
    of a tiny negative number on some CPUs, and every value NaN (seen with 5 steps here). Only then
    the step is taken again with ``eta`` reduced by 1e-6 (relative) from the same generator state,
    so machines without the rounding give exactly the same numbers as before."""
    if _ddim_last_step_misses_the_end(scheduler, t):
        # The end of the chain with set_alpha_to_one: x0 itself (no noise is left at any eta).
        return x0.float()
    gens = step_kwargs.get("generator")
    gen_list = gens if isinstance(gens, list) else ([gens] if isinstance(gens, torch.Generator) else [])
    states = [g.get_state() for g in gen_list] if step_kwargs.get("eta") else []
    out = scheduler.step(x0, t, latents, **step_kwargs).prev_sample
    if states and not torch.isfinite(out).all():
        for g, st in zip(gen_list, states):
            g.set_state(st)
        out = scheduler.step(
            x0, t, latents, **{**step_kwargs, "eta": step_kwargs["eta"] * (1 - 1e-6)}
        ).prev_sample
    return out
