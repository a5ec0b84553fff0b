"""Per-dimension min/max scaling of motion features to [-1, 1] (EDGE's normaliser).

It is a diffusers ``ModelMixin`` so that it saves and loads as a pipeline component
(``config.json`` + safetensors, never pickle).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.modeling_utils import ModelMixin

from .core.motion import MOTION_DIM


class MotionNormalizer(ModelMixin, ConfigMixin):
    """Maps features x (..., dim) to ``2 (x - min) / (max - min) - 1`` per dimension.

    Dimensions that are constant on the fitting set (range below ``eps``) are only shifted, so
    they map to 0 and denormalise back exactly.
    """

    # Loaded with torch_dtype=float16/bfloat16 (any diffusers load path) the min/max stay float32:
    # in half precision they would move the de-normalised motion by millimetres.
    _keep_in_fp32_modules = ["data_min", "data_max"]

    @register_to_config
    def __init__(self, dim: int = MOTION_DIM, eps: float = 1e-6):
        super().__init__()
        self.register_buffer("data_min", -torch.ones(dim))
        self.register_buffer("data_max", torch.ones(dim))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    @torch.no_grad()
    def fit(self, features: torch.Tensor | np.ndarray | Iterable) -> MotionNormalizer:
        """Fit min/max on (..., dim) features, or on an iterable of such arrays (streamed)."""
        if isinstance(features, torch.Tensor | np.ndarray):
            features = [features]
        lo = hi = None
        for f in features:
            f = torch.as_tensor(np.asarray(f) if not isinstance(f, torch.Tensor) else f, dtype=torch.float64)
            if f.shape[-1] != self.config.dim:
                raise ValueError(f"features must be (..., {self.config.dim}), got {tuple(f.shape)}")
            f = f.reshape(-1, self.config.dim)
            if not torch.isfinite(f).all():
                raise ValueError("cannot fit the normaliser on non-finite features")
            mn, mx = f.min(0).values, f.max(0).values
            lo = mn if lo is None else torch.minimum(lo, mn)
            hi = mx if hi is None else torch.maximum(hi, mx)
        if lo is None:
            raise ValueError("cannot fit the normaliser on an empty set")
        self.data_min.copy_(lo.float())
        self.data_max.copy_(hi.float())
        self.fitted.fill_(True)
        return self

    def _scale(self, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        lo = self.data_min.to(like.device, like.dtype)
        rng = (self.data_max - self.data_min).to(like.device, like.dtype)
        const = rng < self.config.eps
        half = torch.where(const, torch.ones_like(rng), rng / 2)
        centre = torch.where(const, lo, lo + rng / 2)
        return centre, half, const

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """(..., dim) raw features -> (..., dim) in [-1, 1] on the fitting set."""
        centre, half, _ = self._scale(x)
        return (x - centre) / half

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        """Inverse of ``normalize``."""
        centre, half, _ = self._scale(x)
        return x * half + centre

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.normalize(x)
