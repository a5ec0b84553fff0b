"""JustLMD: music- and lyrics-driven 3D dance synthesis.

The umbrella package holds the ``justlmd`` command line. The library lives in the
top-level packages ``lmd_dataset`` (data, motion representation, features),
``models`` (the denoiser), ``pipelines`` (``LMDPipeline``, training, evaluation,
exporters) and ``demo`` (the Gradio Space).
"""

__version__ = "0.1.0"
