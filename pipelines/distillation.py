"""Few-step students distilled from a trained ``LMDPipeline`` (``justlmd train`` with ``mode: distill``).

The teacher is an x0-predicting diffusion denoiser sampled with guided DDIM, 50 steps, up to three
forward rows per step (``justlmd.models.sampling``). The student starts as a copy of the teacher and is
trained on the same windows to reproduce the teacher's *guided* sampler with its guidance weights
``(g, g_l)`` folded in: one forward row per window and step. Two methods (``distill.method``):

``"consistency"`` (LCM-style consistency distillation, Song et al. 2023 / Luo et al. 2023)
    On the teacher's trailing DDIM grid ``tau = 19, 39, ..., 999`` (``original_steps`` = 50), for a
    random grid index ``n`` and ``x_t = add_noise(x0, eps, tau_n)``::

        x0_T   = teacher guided x0 at (x_t, tau_n)                 (3 rows: full, music, uncond)
        x_prev = DDIM step of x0_T from tau_n to tau_{n-1}           (deterministic, eta = 0)
        target = f_target(x_prev, tau_{n-1})   (n > 0),   x0_T   (n = 0: the last step is x0 itself)
        loss   = EDGE losses(f_student(x_t, tau_n), target)

    with ``f(x, t) = c_skip(t) x + c_out(t) F(x, t)``, the boundary scalings of diffusers'
    ``LCMScheduler`` (``timestep_scaling`` 10, sigma_data 0.5), so the student's output is exactly
    what ``LCMScheduler.step`` uses, and ``f_target`` an EMA of the student (``target_ema_decay``).
    Sampled by ``LCMScheduler`` (multistep consistency sampling: predict x0, re-noise to the next
    grid time with fresh noise) in ``num_inference_steps`` (1-4) steps.

``"guidance"`` (guidance distillation only, the first stage of Meng et al. 2023)
    ``t`` uniform in ``[0, 1000)``, target = the teacher's guided x0 at ``(x_t, t)``. The student
    folds the guidance in but is still an ordinary x0 model, sampled by DDIM with few steps.

Both fold the guidance in at every noise level unless ``distill.guidance_start`` ... name a
guidance interval (the teacher's sampler's, e.g. 0.2-1 for the real-dancer model): a noise level
whose nearest step of the teacher's ``original_steps`` grid lies outside the music interval is then
guided with ``g = 1``, outside the lyrics one with ``g_l = 0`` (:func:`guidance_at`). Measured on
the real-dancer model's 4-step student, honouring its teacher's 0.2-1 interval made the student
farther from the held-out dancers (README, *Results*), so it is not the default.

Both keep the teacher's normalisers and music recipe, and use the training run's machinery
(accelerate, checkpoints, ``resume=latest``, EMA, time limit). Condition dropout is applied to the
teacher and the student alike, so the student also learns the music-only and lyrics-only rows the
pipeline uses when an input is missing. The exported pipeline records the settings in
``denoiser.config.distillation``; ``LMDPipeline`` then defaults to the student's step count and
runs unguided (its guidance is in its weights).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch

from .training import Trainer

__all__ = ["DISTILL_METHODS", "DistillTrainer", "guidance_at", "teacher_guided_x0"]

DISTILL_METHODS = ("consistency", "guidance")


@torch.no_grad()
def teacher_guided_x0(
    teacher: torch.nn.Module,
    x_t: torch.Tensor,
    t: torch.Tensor,
    batch: dict[str, torch.Tensor],
    drop_music: torch.Tensor,
    drop_lyrics: torch.Tensor,
    g: float | torch.Tensor,
    g_l: float | torch.Tensor,
) -> torch.Tensor:
    """The teacher's guided x0 ``x_u + g (x_full - x_u) + g_l (x_full - x_music)`` with per-sample
    condition drops (one batched forward of ``3 B`` rows).

    Args:
        teacher: x0 denoiser.
        x_t: ``(B, T, 151)`` noisy normalised motion; ``t``: ``(B,)`` time steps.
        batch: ``music (B, T, Dm)``, ``lyrics (B, T, Dl)``, ``active (B, T)``.
        drop_music, drop_lyrics: ``(B,)`` bool: the sample's "full" condition lacks that input
            (the music-only row then equals the full row and the lyrics term vanishes, exactly
            as in ``justlmd.models.sampling`` when an input is missing).
        g, g_l: the guidance weights, one for all samples or ``(B,)`` per sample (a sample outside
            the teacher's guidance interval has ``g = 1``, ``g_l = 0``: its full row alone).
    """
    b = x_t.shape[0]
    ones = torch.ones_like(drop_music)
    dm = torch.cat([drop_music, drop_music, ones])
    dl = torch.cat([drop_lyrics, ones, ones])
    out = teacher(
        torch.cat([x_t] * 3),
        torch.cat([t] * 3),
        music=torch.cat([batch["music"]] * 3),
        lyrics=torch.cat([batch["lyrics"]] * 3),
        lyrics_active=torch.cat([batch["active"]] * 3),
        drop_music=dm,
        drop_lyrics=dl,
    ).sample.float()
    full, music, uncond = out[:b], out[b : 2 * b], out[2 * b :]
    g, g_l = (torch.as_tensor(w, dtype=full.dtype, device=full.device) for w in (g, g_l))
    if g.ndim:
        g = g.view(-1, 1, 1)
    if g_l.ndim:
        g_l = g_l.view(-1, 1, 1)
    return uncond + g * (full - uncond) + g_l * (full - music)


def guidance_at(
    t: torch.Tensor,
    num_train_timesteps: int,
    num_steps: int,
    intervals: tuple[tuple[float, float], tuple[float, float]],
    g: float,
    g_l: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The guidance weights ``(g_t, g_l_t)``, each ``(B,)``, with which the teacher's sampler treats a
    noise level: ``t`` (``(B,)`` training time steps) is taken to the nearest time of the teacher's
    trailing ``num_steps``-step DDIM grid (``999, 979, ..., 19`` for 50 steps; step ``i`` has time
    ``(N - i) k - 1``), and a step outside the music interval has ``g = 1``, outside the lyrics one
    ``g_l = 0``, by the pipeline's rule (``int(start N) <= i < int(end N)``)."""
    from .pipeline_lmd import _guided_steps

    k = num_train_timesteps // num_steps
    grid_index = torch.round((t.float() + 1.0) / k).long().clamp(1, num_steps)  # time (n k) - 1
    step = (num_steps - grid_index).cpu()  # the sampler's step index i, 0 at the noisiest

    def inside(start: float, end: float) -> torch.Tensor:
        guided = torch.ones(num_steps, dtype=torch.bool)
        steps = _guided_steps(start, end, num_steps)  # the pipeline's own rule
        if steps is not None:
            guided[:] = False
            guided[list(steps)] = True
        return guided[step].to(t.device)

    (music, words), ones = intervals, torch.ones_like(t, dtype=torch.float32)
    return torch.where(inside(*music), g * ones, ones), torch.where(inside(*words), g_l * ones, 0.0 * ones)


def _distill_intervals(dc) -> tuple[tuple[float, float], tuple[float, float]]:
    """The config's guidance intervals, checked (an end left out: every noise level; the lyrics
    interval follows the music one), written back to ``dc`` so the card shows them."""
    from ._inputs import resolve_guidance_intervals

    names = ("guidance_start", "guidance_end", "lyrics_guidance_start", "lyrics_guidance_end")
    intervals = resolve_guidance_intervals(
        *(getattr(dc, n) for n in names), names=[f"distill.{n}" for n in names]
    )
    for n, v in zip(names, (*intervals[0], *intervals[1])):
        setattr(dc, n, float(v))
    return intervals


def _interval_record(intervals) -> dict:
    """The ``distillation`` record's interval keys (none when the teacher guides every step)."""
    (ms, me), (ls, le) = intervals
    if (ms, me, ls, le) == (0.0, 1.0, 0.0, 1.0):
        return {}
    return {
        "guidance_start": float(ms), "guidance_end": float(me),
        "lyrics_guidance_start": float(ls), "lyrics_guidance_end": float(le),
    }  # fmt: skip


def _student_weights(folder: Path, student: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The denoiser weights of the student in pipeline ``folder`` (``distill.student_init``),
    checked to fit ``student`` (a copy of the teacher)."""
    from justlmd.models.denoiser import LMDDenoiser

    from .training import architecture_differences

    if not (folder / "denoiser").is_dir():
        raise FileNotFoundError(f"distill.student_init: {folder} is not a pipeline folder (no denoiser/)")
    init = LMDDenoiser.from_pretrained(str(folder / "denoiser"))
    diff = architecture_differences(init, student)
    if diff:
        raise ValueError(f"distill.student_init: {folder}/denoiser does not match the teacher: {diff}")
    return init.state_dict()


class DistillTrainer(Trainer):
    """A :class:`~justlmd.pipelines.training.Trainer` whose model is a student of ``cfg.distill.teacher``."""

    def setup(self) -> None:
        from justlmd.models.diffusion import make_scheduler

        from .pipeline_lmd import load_pipeline

        cfg = self.cfg
        dc = cfg.distill
        if dc.method not in DISTILL_METHODS:
            raise ValueError(f"distill.method must be one of {DISTILL_METHODS}, got {dc.method!r}")
        if dc.num_inference_steps < 1 or dc.original_steps < 2:
            raise ValueError("distill.num_inference_steps must be >= 1 and distill.original_steps >= 2")
        torch.manual_seed(cfg.seed)
        teacher = load_pipeline(dc.teacher)
        if teacher.distillation:
            raise ValueError(
                f"{dc.teacher}: the teacher is itself a distilled student; distil a diffusion model"
            )
        # Guidance left out of the config: what the teacher samples with by default.
        own = teacher.sampler_settings()
        if dc.guidance_scale is None:
            dc.guidance_scale = own["guidance_scale"]
        if dc.lyrics_guidance_scale is None:
            dc.lyrics_guidance_scale = own["lyrics_guidance_scale"]
        self.intervals = _distill_intervals(dc)
        # The student sees exactly the teacher's inputs: its music recipe and normalisers.
        cfg.data.music_recipe = teacher.music_recipe
        self._load_data()
        if self.lyrics_dim != teacher.denoiser.config.lyrics_dim:
            raise ValueError(
                f"the lyrics encoder gives {self.lyrics_dim}-d embeddings, the teacher expects "
                f"{teacher.denoiser.config.lyrics_dim}"
            )
        self.normalizer = teacher.normalizer.float()
        self.music_normalizer = teacher.music_normalizer.float()
        device = self.accelerator.device
        self.teacher = teacher.denoiser.float().to(device).eval().requires_grad_(False)
        student = copy.deepcopy(self.teacher).train().requires_grad_(True)
        if dc.student_init:
            student.load_state_dict(_student_weights(Path(dc.student_init), student))
        student.register_to_config(
            distillation={
                "method": dc.method,
                "guidance_scale": float(dc.guidance_scale),
                "lyrics_guidance_scale": float(dc.lyrics_guidance_scale),
                "num_inference_steps": int(dc.num_inference_steps),
                "teacher": str(dc.teacher),
                **_interval_record(self.intervals),
                **({} if dc.eta is None else {"eta": float(dc.eta)}),
            }
        )
        self.model = student
        self.scheduler = make_scheduler("ddpm")  # alphas_cumprod of the shared cosine schedule
        self.lcm = make_scheduler("lcm", original_inference_steps=dc.original_steps)
        n_train = self.scheduler.config.num_train_timesteps
        k = n_train // dc.original_steps
        self.grid = torch.arange(1, dc.original_steps + 1) * k - 1  # 19, 39, ..., 999
        if dc.method == "consistency":
            self.target = copy.deepcopy(student).eval().requires_grad_(False).to(device)
            # Saved with the run state (before the optimiser's EMA), so resume restores it.
            self.accelerator.register_for_checkpointing(self.target)
        self._setup_optimisation()

    # -------------------------------------------------------------- sampling settings
    def sampler_settings(self) -> tuple[str, int, float, float]:
        dc = self.cfg.distill
        return ("lcm" if dc.method == "consistency" else "ddim"), dc.num_inference_steps, 1.0, 0.0

    # -------------------------------------------------------------- the loss
    def _boundary(self, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        c_skip, c_out = self.lcm.get_scalings_for_boundary_condition_discrete(t.float().clamp(min=0))
        return c_skip.view(-1, 1, 1), c_out.view(-1, 1, 1)

    def _student(self, model, x_t, t, batch, drop_m, drop_l) -> torch.Tensor:
        out = self._forward(model, x_t, t, batch, drop_m, drop_l)
        if self.cfg.distill.method != "consistency":
            return out
        c_skip, c_out = self._boundary(t)
        return c_skip * x_t + c_out * out

    def _loss(self, batch: dict[str, torch.Tensor], gen: torch.Generator, train: bool) -> dict[str, Any]:
        from justlmd.models.diffusion import add_noise
        from justlmd.models.losses import diffusion_losses

        dc = self.cfg.distill
        x0 = batch["x0"]
        b, dev = x0.shape[0], x0.device
        drop_m, drop_l = self._drop_masks(batch, gen, train)
        noise = torch.randn(x0.shape, generator=gen).to(dev)
        abar = self.scheduler.alphas_cumprod.to(dev, torch.float32)
        if dc.method == "consistency":
            n = torch.randint(0, dc.original_steps, (b,), generator=gen)
            t = self.grid[n].to(dev)
            t_prev = torch.where(n > 0, self.grid[(n - 1).clamp(min=0)], torch.full_like(n, -1)).to(dev)
        else:
            t = torch.randint(0, self.scheduler.config.num_train_timesteps, (b,), generator=gen).to(dev)
        x_t = add_noise(self.scheduler, x0, noise, t)
        g, g_l = guidance_at(
            t, self.scheduler.config.num_train_timesteps, dc.original_steps, self.intervals,
            dc.guidance_scale, dc.lyrics_guidance_scale,
        )  # fmt: skip
        x0_teacher = teacher_guided_x0(self.teacher, x_t, t, batch, drop_m, drop_l, g, g_l)
        if dc.method == "consistency":
            with torch.no_grad():
                a_t = abar[t].view(-1, 1, 1)
                a_p = torch.where(t_prev >= 0, abar[t_prev.clamp(min=0)], torch.ones_like(abar[t])).view(
                    -1, 1, 1
                )
                eps = (x_t - a_t.sqrt() * x0_teacher) / (1.0 - a_t).sqrt()
                x_prev = a_p.sqrt() * x0_teacher + (1.0 - a_p).sqrt() * eps
                f_target = self._student(self.target, x_prev, t_prev.clamp(min=0), batch, drop_m, drop_l)
                last = (t_prev < 0).view(-1, 1, 1)
                target = torch.where(last, x0_teacher, f_target)
        else:
            target = x0_teacher
        pred = self._student(self.model, x_t, t, batch, drop_m, drop_l)
        return diffusion_losses(pred, target.detach(), self.normalizer, weights=self.cfg.loss_weights)

    # -------------------------------------------------------------- EMA of the target network
    @torch.no_grad()
    def _after_optimiser_step(self) -> None:
        if self.cfg.distill.method != "consistency":
            return
        decay = float(self.cfg.distill.target_ema_decay)
        student = self.accelerator.unwrap_model(self.model).parameters()
        for p_t, p_s in zip(self.target.parameters(), student):
            p_t.mul_(decay).add_(p_s.detach(), alpha=1.0 - decay)
