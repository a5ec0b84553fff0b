"""``justlmd space``: the Hugging Face Space folder (README front matter, app.py, requirements.txt,
packages.txt, the unpacked wheel) and that the app starts from it alone."""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import subprocess
import sys
import sysconfig
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from conftest import free_port

from justlmd.demo import space

REPO = Path(__file__).resolve().parents[1]


def _front_matter(text: str) -> dict[str, str]:
    m = re.match(r"---\n(.*?)\n---\n", text, re.S)
    assert m, "no front matter"
    return dict(line.split(":", 1) for line in m.group(1).splitlines() if ":" in line)


def test_demo_readme_front_matter_is_the_locked_gradio():
    """demo/README.md is the one source of the Space's front matter: it must name the gradio of
    requirements.lock (what setup installs and the demo is tested with), and python 3.11."""
    fm = {k: v.strip() for k, v in _front_matter((REPO / "demo" / "README.md").read_text()).items()}
    assert fm["sdk"] == "gradio" and fm["app_file"] == "app.py"
    assert fm["sdk_version"] == space.locked_versions()["gradio"]
    assert fm["python_version"].strip("\"'") == "3.11"


def test_space_readme_rewrites_only_sdk_version_and_refuses_a_readme_without_front_matter():
    text = "---\ntitle: T\nsdk: gradio\nsdk_version: 1.0.0\napp_file: app.py\npython_version: '3.11'\n---\n\n# Body\n"
    out, old = space.space_readme(text, "9.9.9")
    assert old == "1.0.0"
    assert out == text.replace("sdk_version: 1.0.0", "sdk_version: 9.9.9")
    assert space.space_readme(out, "9.9.9") == (out, None)
    with pytest.raises(ValueError, match="front matter"):
        space.space_readme("# no front matter\n", "9.9.9")
    with pytest.raises(ValueError, match="python_version"):
        space.space_readme(text.replace("python_version: '3.11'\n", ""), "9.9.9")


def test_requirements_come_from_the_wheel_metadata_pinned_to_the_lock():
    meta = (
        "Metadata-Version: 2.1\nName: justlmd\nVersion: 0.1.0\n"
        "Requires-Dist: torch>=2.2\nRequires-Dist: numpy>=1.24\n"
        'Requires-Dist: gradio>=5.0; extra == "demo"\nRequires-Dist: pytest>=8; extra == "dev"\n'
    )
    lines = space.requirements(meta)
    assert lines[0] == "--extra-index-url https://download.pytorch.org/whl/cpu"
    lock = space.locked_versions()
    assert lines[1:] == [
        f"torch=={lock['torch'].split('+')[0]}",
        f"numpy=={lock['numpy']}",
        f"gradio=={lock['gradio']}",
    ]  # the dev extra is not a Space's business


def test_assemble_refuses_a_non_empty_folder(tmp_path):
    (tmp_path / "keep.txt").write_text("x")
    assert space.main(["--out", str(tmp_path), "--wheel", str(tmp_path / "keep.txt")]) == 2
    assert space.main(["--out", str(tmp_path / "new"), "--wheel", str(tmp_path / "missing.whl")]) == 2
    assert (tmp_path / "keep.txt").read_text() == "x"


def test_the_entry_points_a_space_uses(tmp_path, capsys):
    """The Space's app.py calls ``justlmd.demo.cli.main``; ``demo/app.py`` takes no options."""
    from justlmd.demo import cli

    assert cli.main(["--model", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m justlmd.demo.cli: error: --model") and "model_index.json" in err
    assert cli.main(["--port", "70000"]) == 2
    assert "--port must be within" in capsys.readouterr().err
    assert "from justlmd.demo.cli import main" in space.APP_PY
    res = subprocess.run(
        [sys.executable, str(REPO / "demo" / "app.py"), "--port", "7999"],
        capture_output=True, text=True, timeout=300, env=_clean_env(), cwd=tmp_path,
    )  # fmt: skip
    assert (
        res.returncode == 1 and "takes no options" in res.stderr and "justlmd.demo.cli --help" in res.stderr
    )


def _fresh_venv(where: Path) -> Path:
    """A venv from the base interpreter that sees none of the checkout.

    Its only link to this machine's packages is one path line in a ``.pth`` naming the project
    venv's ``site-packages``: the dependencies (torch, gradio, ...) are borrowed instead of
    downloaded. A path line does not run the ``.pth`` files of that folder, so the editable
    install's import hook (``__editable__.justlmd-*.pth``, which maps ``justlmd`` onto the
    checkout) is never installed; ``--system-site-packages`` would not do here: it would show the
    base interpreter's site-packages, not the project venv's."""
    base = getattr(sys, "_base_executable", None) or sys.executable
    subprocess.run([base, "-m", "venv", "--without-pip", str(where)], check=True, timeout=120)
    py = where / "bin" / "python"
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    (Path(site) / "borrowed-deps.pth").write_text(BORROWED + "\n")
    return py


BORROWED = sysconfig.get_paths()["purelib"]


def _in_checkout(path: str) -> bool:
    """A path inside the checkout, other than the borrowed project venv."""
    p = os.path.abspath(path)
    if p.startswith(sys.prefix + os.sep):
        return False
    return p == str(REPO) or p.startswith(str(REPO) + os.sep)


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(
        PYTHONNOUSERSITE="1", HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", GRADIO_ANALYTICS_ENABLED="False"
    )
    env.update(extra)
    return env


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_space_folder_starts_the_demo_from_a_fresh_venv(tmp_path):
    """Assemble the Space, then run its ``app.py`` with a fresh venv's python from inside the
    folder, as a Space does, and fetch the page.

    Limit: the dependencies are not installed from ``requirements.txt`` (that would download
    gigabytes); the fresh venv borrows the project venv's site-packages (see ``_fresh_venv``).
    What this proves is that the folder's own package, entry file, bundled model and examples
    work without the checkout and without the editable install; that requirements.txt resolves
    from the indexes is a separate, manual check (README, "Hugging Face Space")."""
    out = tmp_path / "space"
    assert space.main(["--out", str(out)]) == 0
    for name in ("README.md", "app.py", "requirements.txt", "packages.txt", ".gitattributes"):
        assert (out / name).is_file(), name
    fm = {k: v.strip() for k, v in _front_matter((out / "README.md").read_text()).items()}
    assert (fm["sdk"], fm["app_file"]) == ("gradio", "app.py")
    assert fm["sdk_version"] == space.locked_versions()["gradio"]
    reqs = (out / "requirements.txt").read_text().splitlines()
    assert f"torch=={importlib.metadata.version('torch').split('+')[0]}" in reqs
    assert "ffmpeg" in (out / "packages.txt").read_text().split()
    model = out / "justlmd" / "pipelines" / "pretrained" / "lmd-synth-tiny"
    assert (model / "denoiser" / "diffusion_pytorch_model.safetensors").is_file()
    assert (out / "justlmd" / "demo" / "examples" / "examples.json").is_file()
    assert not (out / "justlmd" / "lmd_dataset" / "__pycache__").exists()

    py = _fresh_venv(tmp_path / "venv")
    # Inside the folder, the fresh venv imports the folder's package, finds the bundled model
    # there, and has no way to the checkout.
    probe = (
        "import json, sys, justlmd, justlmd.demo.cli, justlmd.pipelines.generate_cli as g; "
        "print(json.dumps({'pkg': justlmd.__file__, 'model': str(g.default_model_path()), "
        "'path': sys.path, 'meta_path': [repr(f) for f in sys.meta_path]}))"
    )
    res = subprocess.run(
        [str(py), "-c", probe], cwd=out, env=_clean_env(), capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr[-3000:]
    seen = json.loads(res.stdout.strip().splitlines()[-1])
    assert Path(seen["pkg"]).resolve() == (out / "justlmd" / "__init__.py").resolve()
    assert Path(seen["model"]).resolve() == model.resolve()
    assert not [p for p in seen["path"] if p and _in_checkout(p)], seen["path"]
    assert not [f for f in seen["meta_path"] if "editable" in f.lower()], seen["meta_path"]
    # The checkout itself would be importable through the borrowed site-packages only via the
    # editable hook; from elsewhere, with the hook absent, justlmd must not be found at all.
    res = subprocess.run(
        [str(py), "-c", "import justlmd"], cwd=tmp_path, env=_clean_env(), capture_output=True, text=True
    )
    assert res.returncode != 0 and "No module named 'justlmd'" in res.stderr

    port = free_port()
    log = tmp_path / "app.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            [str(py), "app.py"], cwd=out, stdout=fh, stderr=subprocess.STDOUT,
            env=_clean_env(GRADIO_SERVER_NAME="127.0.0.1", GRADIO_SERVER_PORT=str(port)),
        )  # fmt: skip
    try:
        deadline, page = time.monotonic() + 180, None
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                pytest.fail(f"app.py exited with {proc.returncode}:\n{log.read_text()[-4000:]}")
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as r:
                    if r.status == 200:
                        page = r.read().decode("utf-8", "replace")
                        break
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                pass
            time.sleep(1.0)
        assert page is not None, f"no 200 from / within 180 s:\n{log.read_text()[-4000:]}"
        # gradio sets the <title> in the browser; the page carries the demo's config.
        assert "window.gradio_config" in page or "gradio_config = " in page
        assert '"title":"JustLMD: dance to music and lyrics"' in page
        assert "# JustLMD: dance to music and lyrics" in page and "Generate dance" in page
        text = log.read_text()
        loading = re.search(r"JustLMD demo: loading (\S+) \.\.\.", text)
        assert loading, text[-3000:]
        assert Path(loading.group(1)).resolve() == model.resolve()
        assert not [p for p in re.findall(rf"{re.escape(str(REPO))}[^\s'\"]*", text) if _in_checkout(p)], (
            text[-3000:]
        )
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=30)
