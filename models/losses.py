"""Training losses of the x0-predicting denoiser (EDGE's four terms, DESIGN.md §5).

``total = w_simple * simple + w_velocity * velocity + w_fk * fk + w_foot * foot_skate`` with EDGE's
weights 0.636 / 2.964 / 0.646 / 10.942 by default:

* ``simple``: MSE between predicted and true x0, all 151 normalised dimensions.
* ``velocity``: MSE between frame-to-frame differences of predicted and true x0, on the
  non-contact dimensions (root position + rotations), as in EDGE's code: contact labels are
  binary, so their "velocity" is a spike train and not a smoothness target.
* ``fk``: MSE between joint positions (metres) from forward kinematics of the *denormalised*
  predicted and true features (``justlmd.lmd_dataset.core.motion.features_to_joints``). (EDGE's released code
  runs FK on normalised features, its ``unnormalize`` calls being commented out; here the FK sees
  real rotations and metres.)
* ``foot_skate``: mean squared velocity (m/frame) of the predicted foot joints (l/r ankle,
  l/r foot) at frames where the *predicted* contact channel, denormalised, exceeds
  ``contact_threshold`` (0.95), i.e. feet the model says are planted are pushed to stand still.
  Averaged over all frames x 4 feet x 3 axes, zeros included, as in EDGE.

With a ``padding_mask`` every term averages over valid frames only (difference terms over pairs of
consecutive valid frames). All terms are computed in float32, so they are safe under fp16/bf16
autocast, and are differentiable with respect to ``x0_pred``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Protocol

import torch

__all__ = ["LossWeights", "diffusion_losses"]


class _Denormalizer(Protocol):
    def denormalize(self, x: torch.Tensor) -> torch.Tensor: ...


@dataclass(frozen=True)
class LossWeights:
    """Weights of the four loss terms (EDGE's defaults)."""

    simple: float = 0.636
    velocity: float = 2.964
    fk: float = 0.646
    foot_skate: float = 10.942


def _weights(weights: LossWeights | Mapping[str, float] | None) -> LossWeights:
    if weights is None:
        return LossWeights()
    if isinstance(weights, LossWeights):
        return weights
    if isinstance(weights, Mapping):
        known = set(asdict(LossWeights()))
        unknown = set(weights) - known
        if unknown:
            raise ValueError(f"unknown loss weight(s) {sorted(unknown)}; expected some of {sorted(known)}")
        return LossWeights(**{k: float(v) for k, v in weights.items()})
    raise ValueError(f"weights must be LossWeights, a mapping or None, got {type(weights).__name__}")


def _masked_mean(
    values: torch.Tensor,
    mask: torch.Tensor | None,
    sample_weights: torch.Tensor | None = None,
    frame_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Mean of ``values (B, T, ...)`` over entries whose frame is True in ``mask (B, T)``, each
    sample's entries scaled by ``sample_weights (B,)`` and each frame's by ``frame_weights (B, T)``
    (the denominator is not: a weight of 2 counts that error twice)."""
    if sample_weights is not None:
        values = values * sample_weights.to(values.dtype).reshape((-1,) + (1,) * (values.ndim - 1))
    if frame_weights is not None:
        values = values * frame_weights.to(values.dtype).reshape(
            frame_weights.shape + (1,) * (values.ndim - 2)
        )
    if mask is None:
        return values.mean()
    m = mask.to(values.dtype).reshape(mask.shape + (1,) * (values.ndim - 2))
    per_frame = values[0, 0].numel()
    return (values * m).sum() / (m.sum() * per_frame).clamp_min(1.0)


def diffusion_losses(
    x0_pred: torch.Tensor,
    x0_true: torch.Tensor,
    normalizer: _Denormalizer | None,
    weights: LossWeights | Mapping[str, float] | None = None,
    padding_mask: torch.Tensor | None = None,
    contact_threshold: float = 0.95,
    sample_weights: torch.Tensor | None = None,
    frame_weights: torch.Tensor | None = None,
    check_weights: bool = True,
) -> dict[str, torch.Tensor]:
    """EDGE's loss terms and their weighted total.

    Args:
        x0_pred: ``(B, T, 151)`` predicted clean motion, normalised features (requires grad).
        x0_true: ``(B, T, 151)`` true clean motion, normalised features.
        normalizer: anything with ``.denormalize(x)`` mapping normalised features back to the raw
            151-d features (``justlmd.lmd_dataset.normalizer.MotionNormalizer``). May be None only if the
            ``fk`` and ``foot_skate`` weights are 0 (those terms then report 0).
        weights: :class:`LossWeights` or a mapping with some of ``simple``, ``velocity``, ``fk``,
            ``foot_skate``; None = EDGE's defaults.
        padding_mask: ``(B, T)`` bool, True = valid frame; None = all valid.
        contact_threshold: denormalised predicted contact above which a foot counts as planted.
        sample_weights: ``(B,)`` per-sample factors on every term (e.g. the timestep weighting of
            :func:`justlmd.models.diffusion.min_snr_weights`); None = 1.
        frame_weights: ``(B, T)`` non-negative per-frame factors on every term (e.g. more weight
            on the frames of lyric lines that call for a gesture); the two-frame terms
            (``velocity``, ``foot_skate``) take the mean of their two frames'. None = 1.
        check_weights: check that ``frame_weights`` are finite and >= 0. That check copies a flag
            from the device every call (a host sync per step on a GPU); a trainer that builds the
            weights itself passes False.

    Returns:
        dict of scalar float32 tensors: ``simple``, ``velocity``, ``fk``, ``foot_skate`` (unweighted)
        and ``total`` (weighted sum, the one to back-propagate).
    """
    from justlmd.lmd_dataset.core.motion import CONTACT_SLICE, MOTION_DIM, features_to_joints
    from justlmd.lmd_dataset.core.skeleton import FOOT_JOINTS

    w = _weights(weights)
    if x0_pred.shape != x0_true.shape:
        raise ValueError(f"x0_pred shape {tuple(x0_pred.shape)} != x0_true shape {tuple(x0_true.shape)}")
    if x0_pred.ndim != 3 or x0_pred.shape[-1] != MOTION_DIM:
        raise ValueError(f"x0_pred must be (B, T, {MOTION_DIM}), got {tuple(x0_pred.shape)}")
    b, t, _ = x0_pred.shape
    if t < 2:
        raise ValueError(f"the losses need at least 2 frames (velocity terms), got T = {t}")
    mask = None
    pair_mask = None
    if padding_mask is not None:
        if padding_mask.shape != (b, t):
            raise ValueError(f"padding_mask must be (B, T) = ({b}, {t}), got {tuple(padding_mask.shape)}")
        mask = padding_mask.to(device=x0_pred.device, dtype=torch.bool)
        pair_mask = mask[:, 1:] & mask[:, :-1]
    if sample_weights is not None and tuple(sample_weights.shape) != (b,):
        raise ValueError(f"sample_weights must be (B,) = ({b},), got {tuple(sample_weights.shape)}")
    sw = None if sample_weights is None else sample_weights.to(x0_pred.device).float()
    fw = fw_pair = None
    if frame_weights is not None:
        if tuple(frame_weights.shape) != (b, t):
            raise ValueError(f"frame_weights must be (B, T) = ({b}, {t}), got {tuple(frame_weights.shape)}")
        fw = frame_weights.to(x0_pred.device).float()
        if check_weights and (bool((fw < 0).any()) or not bool(torch.isfinite(fw).all())):
            raise ValueError("frame_weights must be finite and >= 0")
        fw_pair = 0.5 * (fw[:, 1:] + fw[:, :-1])

    pred = x0_pred.float()
    true = x0_true.float().to(pred.device)
    zero = pred.new_zeros(())

    simple = _masked_mean((pred - true).square(), mask, sw, fw)

    # Contacts are dims 0:4 (CONTACT_SLICE); the smoothness target is the rest.
    body = slice(CONTACT_SLICE.stop, MOTION_DIM)
    v_pred = pred[:, 1:, body] - pred[:, :-1, body]
    v_true = true[:, 1:, body] - true[:, :-1, body]
    velocity = _masked_mean((v_pred - v_true).square(), pair_mask, sw, fw_pair)

    need_fk = w.fk != 0.0 or w.foot_skate != 0.0
    if need_fk and normalizer is None:
        raise ValueError("a normalizer (with .denormalize) is needed for the fk / foot_skate losses")
    if need_fk:
        raw_pred = normalizer.denormalize(pred).float()
        with torch.no_grad():
            raw_true = normalizer.denormalize(true).float()
            joints_true = features_to_joints(raw_true)
        joints_pred = features_to_joints(raw_pred)  # (B, T, 24, 3) metres
        fk = _masked_mean((joints_pred - joints_true).square(), mask, sw, fw)

        feet = joints_pred[:, :, list(FOOT_JOINTS)]  # (B, T, 4, 3)
        foot_v = feet[:, 1:] - feet[:, :-1]  # velocity attributed to the earlier frame, as EDGE
        planted = (raw_pred[:, :-1, CONTACT_SLICE] > contact_threshold).detach()  # (B, T-1, 4)
        foot_skate = _masked_mean((foot_v * planted[..., None]).square(), pair_mask, sw, fw_pair)
    else:
        fk = zero
        foot_skate = zero

    total = w.simple * simple + w.velocity * velocity + w.fk * fk + w.foot_skate * foot_skate
    return {"simple": simple, "velocity": velocity, "fk": fk, "foot_skate": foot_skate, "total": total}
