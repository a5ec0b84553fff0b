"""The ``datasets`` side: the builders (``builder`` for JustLMD-layout folders, ``aistpp_builder``),
the Hub layout export (``export``), the push (``push``) and ``justlmd prepare`` (``prepare``)."""
