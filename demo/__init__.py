"""The JustLMD Gradio demo: ``demo.app.build_demo`` (a Hugging Face Space entry) and ``justlmd demo``.

Nothing is imported here, so ``import demo.cli`` stays light (gradio loads with ``demo.app``).
"""
