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

#: Rows per block when fitting (about 40 MB of float32 features at 151 dims).
_FIT_BLOCK_ROWS = 65536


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
        """Fit min/max on (..., dim) features, or on an iterable of such arrays (streamed).

        Works through a large array in blocks of rows, in its own dtype: min and max need no
        wider type, and a float64 copy of a training set (hours of clips) would double its memory."""
        if isinstance(features, torch.Tensor | np.ndarray):
            features = [features]
        lo = hi = None
        for f in features:
            f = f if isinstance(f, torch.Tensor) else torch.as_tensor(np.asarray(f))
            if not f.is_floating_point():
                f = f.double()
            if f.shape[-1] != self.config.dim:
                raise ValueError(f"features must be (..., {self.config.dim}), got {tuple(f.shape)}")
            f = f.reshape(-1, self.config.dim)
            for block in torch.split(f, _FIT_BLOCK_ROWS):
                if not torch.isfinite(block).all():
                    raise ValueError("cannot fit the normaliser on non-finite features")
                if not len(block):
                    continue
                mn, mx = block.min(0).values.double(), block.max(0).values.double()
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
