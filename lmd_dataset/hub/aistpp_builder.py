"""AIST++ real dance as a ``datasets`` builder: :class:`AISTPP`, config ``aistpp``.

One row per clean piece of an AIST++ sequence (:func:`justlmd.lmd_dataset.ingest.aistpp.load_aistpp`:
glitches repaired or cut, floor at y = 0, beat phase estimated), with the columns of the JustLMD
``songs`` config (``poses``, ``trans``, the 151-d ``motion``, ``has_audio`` False, ``audio`` None,
no lyrics) so that code written for JustLMD reads it unchanged, plus AIST++'s own (``dancer``,
``genre``, ``situation``, ``music``, ``bpm``, ``beat_phase``, ``beat_plv``, ``sequence``,
``first_frame``, ``repaired_frames``). Splits: ``test`` = the held-out dancers
(:data:`~justlmd.lmd_dataset.ingest.aistpp.HELD_OUT_DANCERS`), ``train`` = the others.

    b = AISTPP(data_dir="../shared/aistpp"); b.download_and_prepare(); ds = b.as_dataset()
    justlmd prepare --raw ../shared/aistpp --config aistpp --out aistpp   # Parquet + card; load_dataset("aistpp")

AIST++ is CC BY 4.0: credit :data:`~justlmd.lmd_dataset.ingest.aistpp.CREDIT` in anything made from it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import datasets
import numpy as np

from ..ingest.aistpp import CREDIT, HELD_OUT_DANCERS

CONFIG_NAME = "aistpp"


def aistpp_features() -> datasets.Features:
    """Features of the ``aistpp`` config: the ``songs`` columns plus AIST++'s metadata."""
    from .builder import songs_features

    f = dict(songs_features())
    f.update(
        {
            "sequence": datasets.Value("string"),
            "first_frame": datasets.Value("int32"),
            "dancer": datasets.Value("string"),
            "genre": datasets.Value("string"),
            "situation": datasets.Value("string"),
            "music": datasets.Value("string"),
            "bpm": datasets.Value("float32"),
            "beat_phase": datasets.Value("float32"),
            "beat_plv": datasets.Value("float32"),
            "repaired_frames": datasets.Value("int32"),
        }
    )
    return datasets.Features(f)


class AISTPPConfig(datasets.BuilderConfig):
    """Config of :class:`AISTPP`: ``held_out`` dancers go to ``test``; ``min_seconds``: shorter
    pieces (after cutting glitches) are dropped."""

    held_out: tuple[str, ...] = HELD_OUT_DANCERS
    min_seconds: float = 2.0


class AISTPP(datasets.GeneratorBasedBuilder):
    """AIST++ dance motion (real dancers, no audio) in the JustLMD schema (module docstring)."""

    BUILDER_CONFIG_CLASS = AISTPPConfig
    BUILDER_CONFIGS = [
        AISTPPConfig(name=CONFIG_NAME, description="AIST++ real dance, one row per clean piece.")
    ]
    DEFAULT_CONFIG_NAME = CONFIG_NAME
    DEFAULT_WRITER_BATCH_SIZE = 16

    def __init__(self, *args, dataset_name: str | None = "aistpp", **kwargs):
        super().__init__(*args, dataset_name=dataset_name, **kwargs)

    def _info(self) -> datasets.DatasetInfo:
        return datasets.DatasetInfo(
            description="AIST++ dance motion (SMPL fits of professional dancers), cleaned; no music.",
            features=aistpp_features(),
            citation=CREDIT,
            license="cc-by-4.0",
        )

    def _split_generators(self, dl_manager) -> list[datasets.SplitGenerator]:
        from ..ingest.aistpp import sequence_files

        if not self.config.data_dir:
            raise ValueError("AISTPP needs data_dir: the AIST++ folder (motions/*.npz)")
        files = sequence_files(self.config.data_dir)
        held = set(self.config.held_out)

        def dancer(f: Path) -> str | None:
            return next((p for p in f.stem.split("_") if p.startswith("d") and p[1:].isdigit()), None)

        train = [f for f in files if dancer(f) not in held]
        test = [f for f in files if dancer(f) in held]
        # A split without files is left out (a folder of held-out dancers only has no train split).
        return [
            datasets.SplitGenerator(name=name, gen_kwargs={"files": fs})
            for name, fs in ((datasets.Split.TRAIN, train), (datasets.Split.TEST, test))
            if fs
        ]

    def _generate_examples(self, files: list[Path]) -> Iterator[tuple[str, dict[str, Any]]]:
        from ..ingest.aistpp import load_sequence

        for f in files:
            for pc in load_sequence(f, min_seconds=self.config.min_seconds):
                m = pc.motion
                yield pc.name, {
                    "id": pc.name, "group": f"AIST++ {pc.genre}", "synthetic": False, "has_audio": False,
                    "fps": float(m.fps), "num_frames": m.num_frames, "betas": np.zeros(10, np.float32),
                    "poses": m.poses, "trans": m.trans, "motion": m.features(), "audio": None,
                    "audio_duration": None, "motion_offset": 0.0, "lyrics": [], "words": [],
                    "sequence": pc.sequence, "first_frame": pc.first_frame, "dancer": pc.dancer,
                    "genre": pc.genre, "situation": pc.situation, "music": pc.music, "bpm": pc.bpm,
                    "beat_phase": pc.beat_phase, "beat_plv": pc.beat_plv, "repaired_frames": pc.repaired_frames,
                }  # fmt: skip


__all__ = ["AISTPP", "AISTPPConfig", "CONFIG_NAME", "aistpp_features"]
