"""``LMDPipeline`` (diffusers), training, evaluation and exporters.

``from pipelines import LMDPipeline``; diffusers records the pipeline's components by module
path (``models.denoiser``, ``lmd_dataset.normalizer``) in ``model_index.json``.
"""

from .pipeline_lmd import LMDPipeline, LMDPipelineOutput, load_pipeline

__all__ = ["LMDPipeline", "LMDPipelineOutput", "load_pipeline"]
