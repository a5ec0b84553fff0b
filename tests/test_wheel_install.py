"""The built wheel, installed without extras into a clean venv by pip's own resolution.

What a user gets from ``pip install justlmd-*.whl``: the core dependencies only (at the versions of
``requirements.lock``, with the CPU torch it pins), no editable hook, no checkout on the path. Core
outputs work (``justlmd export --to glb``); a command that needs an extra says in one line which
extra to install (``justlmd demo --help``). Slow (a real install, from pip's cache when warm).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from justlmd.demo import space
from justlmd.lmd_dataset.core.motion import Motion

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_a_plain_wheel_install_exports_glb_and_names_the_demo_extra(tmp_path):
    wheel = space.build_wheel(REPO, tmp_path / "dist")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(PIP_DISABLE_PIP_VERSION_CHECK="1", HF_HUB_OFFLINE="1")
    lock = REPO / "requirements.lock"
    proc = subprocess.run(
        [str(py), "-m", "pip", "install", "-q", "-c", str(lock), str(wheel)],
        capture_output=True, text=True, timeout=1800, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    # No extra came along, and the package is the wheel's, not the checkout's.
    shown = subprocess.run([str(py), "-m", "pip", "show", "gradio"], capture_output=True, text=True, env=env)
    assert shown.returncode != 0, "gradio was installed without the demo extra"
    where = subprocess.run(
        [str(py), "-c", "import justlmd, sys; print(justlmd.__file__)"],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert str(venv) in where.stdout and str(REPO) not in where.stdout

    motion = tmp_path / "dance.npz"
    t = np.arange(60) / 30.0
    poses = np.zeros((60, 72), np.float32)
    poses[:, 16 * 3 + 2] = np.sin(2 * np.pi * t).astype(np.float32)
    Motion(poses=poses, trans=np.tile([0.0, 0.93, 0.0], (60, 1)).astype(np.float32)).save_npz(motion)
    cli = venv / "bin" / "justlmd"
    out = subprocess.run(
        [str(cli), "export", str(motion), "--to", "glb", "--out", str(tmp_path / "dance.glb")],
        capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    assert (tmp_path / "dance.glb").read_bytes()[:4] == b"glTF"
    assert len((out.stdout + out.stderr).strip().splitlines()) == 1

    demo = subprocess.run(
        [str(cli), "demo", "--help"], capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path
    )
    assert demo.returncode == 2
    lines = (demo.stdout + demo.stderr).strip().splitlines()
    assert lines == [
        "justlmd demo: error: needs the 'gradio' package of the 'demo' extra: pip install \"justlmd[demo]\""
    ]
