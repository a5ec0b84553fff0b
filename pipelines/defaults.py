"""A diffusion model's sampler defaults (EDGE's settings), in one place for the pipeline, training
(its sample metrics and export), distillation, the CLI and the demo. A model folder may set its
own (``LMDPipeline.sampler_defaults``, in ``model_index.json``); a distilled student's come from
its own config (``LMDPipeline.distillation``)."""

NUM_INFERENCE_STEPS = 50  # DDIM steps
GUIDANCE_SCALE = 2.0  # g in x0 = x_u + g (x_full - x_u) + g_l (x_full - x_music)
LYRICS_GUIDANCE_SCALE = 1.0  # g_l
ETA = 1.0  # DDIM noise
GUIDANCE_START, GUIDANCE_END = 0.0, 1.0  # the guided fraction of the steps: all of them
STUDENT_STEPS = 4  # a distilled student that does not say its own
BEAT_SNAP = True  # re-time the dance onto the tracked beats (lmd_dataset.core.beat_snap)
