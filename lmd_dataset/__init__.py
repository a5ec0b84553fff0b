"""JustLMD data: the SMPL motion representation, music and lyrics features, the ``datasets``
builder, LMD-Synth and the metrics.

Submodules are imported on use (``from justlmd.lmd_dataset.motion import Motion``) so that light
commands do not pay for torch, librosa or datasets.
"""

__all__ = ["MotionNormalizer"]


def __getattr__(name: str):
    # diffusers' loader resolves components as ``getattr(import_module("lmd_dataset"), cls)``.
    if name == "MotionNormalizer":
        from .normalizer import MotionNormalizer

        return MotionNormalizer
    if name == "JustLMD":
        from .builder import JustLMD

        return JustLMD
    raise AttributeError(name)
