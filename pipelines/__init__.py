"""``LMDPipeline`` (diffusers), training, evaluation and exporters.

``from pipelines import LMDPipeline``. diffusers records the pipeline's components by module
path (``justlmd.models.denoiser``, ``justlmd.lmd_dataset.normalizer``) in ``model_index.json``. Names are
imported lazily so ``justlmd.pipelines.export`` does not pay for diffusers.
"""

__all__ = ["LMDPipeline", "LMDPipelineOutput", "LMDWarning", "load_pipeline", "resolve_device"]

_FROM_INPUTS = ("LMDWarning", "resolve_device")  # light: no diffusers


def __getattr__(name: str):
    if name in _FROM_INPUTS:
        from . import _inputs

        return getattr(_inputs, name)
    if name in __all__:
        from . import pipeline_lmd

        return getattr(pipeline_lmd, name)
    raise AttributeError(name)
