"""requirements.lock is what scripts/setup.sh installs: exact versions, the same on every machine."""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import pytest

from justlmd.demo import space

REPO = Path(__file__).resolve().parents[1]


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def test_the_lock_pins_every_dependency_of_the_project_and_its_extras():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    lock = space.locked_versions(REPO / "requirements.lock")
    meta = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    deps = list(meta["dependencies"]) + [d for extra in meta["optional-dependencies"].values() for d in extra]
    names = {_norm(re.match(r"[A-Za-z0-9._-]+", d).group(0)) for d in deps}
    missing = sorted(n for n in names if n not in lock)
    assert not missing, f"requirements.lock lacks {missing}: run bash scripts/lock.sh"
    bad = [ln for ln in (REPO / "requirements.lock").read_text().splitlines() if ln and not ln.startswith("#")
           and not re.fullmatch(r"[A-Za-z0-9._-]+==[A-Za-z0-9.+!_-]+", ln)]  # fmt: skip
    assert not bad, f"lines of requirements.lock that are not exact pins: {bad[:5]}"


def test_setup_installed_the_locked_versions():
    """Every locked package is installed at exactly the locked version (torch and torchcodec are
    left to the user when they brought their own torch, as scripts/setup.sh does)."""
    lock = space.locked_versions(REPO / "requirements.lock")
    torch_v = importlib.metadata.version("torch").split("+")[0]
    own_torch = torch_v != lock["torch"].split("+")[0]
    wrong = []
    for name, version in lock.items():
        if own_torch and name in ("torch", "torchcodec"):
            continue
        try:
            have = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            wrong.append(f"{name} (not installed; lock {version})")
            continue
        if have.split("+")[0] != version.split("+")[0]:
            wrong.append(f"{name} {have} (lock {version})")
    if own_torch and not wrong:
        pytest.skip(f"torch {torch_v} is the user's own (the lock has {lock['torch']}); the rest matches")
    assert not wrong, "installed versions differ from requirements.lock: " + ", ".join(wrong)
