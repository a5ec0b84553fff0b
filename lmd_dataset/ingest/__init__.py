"""Readers that bring other material into the JustLMD layout: a new song (``song``, ``justlmd
ingest``), AIST++ (``aistpp``) and the training music library (``music_library``)."""


def __getattr__(name: str):
    # 0.1's ``justlmd.lmd_dataset.ingest`` was the module that is now ``ingest.song``: its names
    # (``ingest_song``, ``IngestError``, ...) still resolve here.
    if name.startswith("__") or name == "song":
        raise AttributeError(name)
    import importlib

    song = importlib.import_module(f"{__name__}.song")
    try:
        return getattr(song, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
