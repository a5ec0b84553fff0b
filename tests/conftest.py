"""Shared test fixtures. Tests run offline and single-threaded (2-core CI machines)."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SAMPLE_DIR = REPO.parent / "shared" / "justlmd_sample"


@pytest.fixture(scope="session")
def sample_dir() -> Path:
    """The real JustLMD sample beside the repo (``../shared/justlmd_sample``), or skip."""
    if not SAMPLE_DIR.is_dir():
        pytest.skip("../shared/justlmd_sample is not present")
    return SAMPLE_DIR


@pytest.fixture(scope="session")
def sample_motion_songs(sample_dir: Path) -> list[Path]:
    """Song folders of the sample that carry a ``smplfull.json``."""
    songs = sorted(p.parent for p in sample_dir.glob("Songs_*/*/smplfull.json"))
    songs += sorted(p.parent.parent for p in sample_dir.glob("Songs_*/*/output-smpl-3d/smplfull.json"))
    if not songs:
        pytest.skip("no smplfull.json in the sample")
    return songs


@pytest.fixture(scope="session")
def synth_dir(tmp_path_factory) -> Path:
    """Three 30 s LMD-Synth songs (synthetic, seed 11), made once per test session; read only."""
    from justlmd.lmd_dataset.synth.generate import generate_dataset

    out = tmp_path_factory.mktemp("synth") / "lmd-synth-tiny"
    generate_dataset(out, seed=11, workers=1, tiny=True, progress=False)
    return out


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (servers in tests stay on loopback)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
