"""LMDPipeline for diffusers' custom-pipeline loading; needs `pip install justlmd`."""

from justlmd.pipelines.pipeline_lmd import LMDPipeline  # noqa: F401
