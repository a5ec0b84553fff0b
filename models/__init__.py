"""The cross-modal motion denoiser, its diffusion schedulers, guided sampling and training losses.

``LMDDenoiser`` is exported here because diffusers records a component as
``("models", "LMDDenoiser")`` in ``model_index.json`` and resolves it as
``getattr(importlib.import_module("models"), "LMDDenoiser")`` on load.
"""

from .denoiser import PRESETS, ConditionCache, LMDDenoiser, LMDDenoiserOutput
from .diffusion import SCHEDULERS, add_noise, make_scheduler
from .losses import LossWeights, diffusion_losses
from .sampling import Conditioning, GuidedCondition, predict_x0, predict_x0_guided, prepare_guidance, sample

__all__ = [
    "PRESETS",
    "SCHEDULERS",
    "ConditionCache",
    "Conditioning",
    "GuidedCondition",
    "LMDDenoiser",
    "LMDDenoiserOutput",
    "LossWeights",
    "add_noise",
    "diffusion_losses",
    "make_scheduler",
    "predict_x0",
    "predict_x0_guided",
    "prepare_guidance",
    "sample",
]
