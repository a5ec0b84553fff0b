"""The JustLMD Gradio demo: ``justlmd.demo.app.build_demo`` (a Hugging Face Space entry) and ``justlmd demo``.

Nothing is imported here, so ``import justlmd.demo.cli`` stays light (gradio loads with ``justlmd.demo.app``).
"""
