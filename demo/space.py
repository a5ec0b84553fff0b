"""``justlmd space --out DIR`` (or ``python -m justlmd.demo.space --out DIR``): assemble a Hugging
Face Space folder that builds as it is.

The folder holds:

* ``README.md``: ``demo/README.md`` (it carries the Space front matter: sdk gradio, app_file,
  python_version), with ``sdk_version`` set to the gradio installed here;
* ``app.py``: the entry a Space runs (``python app.py``): the demo on ``$GRADIO_SERVER_NAME`` /
  ``$GRADIO_SERVER_PORT``, 0.0.0.0:7860 unless they say otherwise;
* ``justlmd/`` and ``justlmd-<version>.dist-info/``: the project's wheel, unpacked, i.e. exactly
  what ``pip install justlmd-<version>-py3-none-any.whl`` puts into ``site-packages``, with the
  bundled model (``justlmd/pipelines/pretrained/lmd-synth-tiny``) and the demo's examples as
  package data. ``app.py`` imports it from its own folder;
* ``requirements.txt``: the package's dependencies and its ``demo`` extra, read from the wheel's
  metadata (so ``pyproject.toml`` stays the one list of names), each pinned to the version
  installed here (the versions the tests ran with; torchcodec is built against one torch, and
  gradio must be the front matter's ``sdk_version``), torch from the CPU wheel index;
* ``packages.txt``: the Debian packages the app needs at run time (``ffmpeg``: the video encoder,
  and the libraries torchcodec decodes audio with);
* ``.gitattributes``: the binary files (weights, audio) as Git LFS, as the Hub requires.

Why not the wheel itself referenced from ``requirements.txt``: a Space installs
``requirements.txt`` on its own (the file is mounted alone into the build step, before the
repository is copied in), so a path to a wheel inside the repository does not exist then. The
unpacked wheel needs nothing at build time and is importable from ``app.py``'s folder.

The wheel is built from the source checkout (``--source``, default: the checkout this package is
imported from) or taken as given (``--wheel``).
"""

from __future__ import annotations

import argparse
import email.parser
import importlib.metadata
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

#: Debian packages a Space needs (``packages.txt``). fluidsynth and espeak-ng (scripts/setup.sh)
#: only make LMD-Synth data and the examples; the demo does not run them.
APT_PACKAGES = ("ffmpeg",)
#: The CPU wheels of torch (the Space has no GPU unless you pick one; then drop this line).
TORCH_INDEX = "https://download.pytorch.org/whl/cpu"
EXTRA = "demo"
DESCRIPTION = "assemble a Hugging Face Space folder (the demo, the package, its requirements)"

APP_PY = '''"""Hugging Face Space entry (written by `justlmd space`): the JustLMD demo.

Listens on $GRADIO_SERVER_NAME:$GRADIO_SERVER_PORT (0.0.0.0:7860 unless set, as Spaces expect);
the model is $JUSTLMD_MODEL, else the bundled one. Options: python app.py --help.
"""

import os
import sys

os.environ.setdefault("GRADIO_SERVER_NAME", "0.0.0.0")
os.environ.setdefault("GRADIO_SERVER_PORT", "7860")

from justlmd.demo.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
'''

GITATTRIBUTES = """\
*.safetensors filter=lfs diff=lfs merge=lfs -text
*.bin filter=lfs diff=lfs merge=lfs -text
*.npz filter=lfs diff=lfs merge=lfs -text
*.flac filter=lfs diff=lfs merge=lfs -text
*.wav filter=lfs diff=lfs merge=lfs -text
*.mp3 filter=lfs diff=lfs merge=lfs -text
*.ogg filter=lfs diff=lfs merge=lfs -text
*.csv filter=lfs diff=lfs merge=lfs -text
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="the Space folder to write (must be empty or new)")
    parser.add_argument(
        "--source",
        default=None,
        help="the JustLMD source checkout to build the wheel from (default: the one this package is imported from)",
    )
    parser.add_argument("--wheel", default=None, help="use this justlmd wheel instead of building one")
    parser.add_argument("--force", action="store_true", help="replace the contents of a non-empty --out")


def default_source() -> Path | None:
    """The checkout this package is imported from (an editable install), else None."""
    import justlmd

    root = Path(justlmd.__file__).resolve().parents[1]
    pyproject = root / "pyproject.toml"
    if pyproject.is_file() and re.search(r'^name = "justlmd"', pyproject.read_text(), re.M):
        return root
    return None


def build_wheel(source: Path, out_dir: Path) -> Path:
    """``pip wheel --no-deps`` of the checkout into ``out_dir`` (no build isolation when
    setuptools is importable here: nothing is downloaded)."""
    if not (source / "pyproject.toml").is_file():
        raise FileNotFoundError(f"--source {source}: no pyproject.toml there (a JustLMD checkout)")
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out_dir), str(source)]
    try:
        import setuptools  # noqa: F401

        cmd.insert(4, "--no-build-isolation")
    except ImportError:
        pass
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"building the wheel failed:\n{proc.stderr[-3000:]}")
    wheels = sorted(out_dir.glob("justlmd-*.whl"))
    if not wheels:
        raise RuntimeError(f"pip wheel wrote no justlmd wheel into {out_dir}")
    return wheels[-1]


#: The checkout's lock of exact versions (``scripts/lock.sh``); absent in an installed wheel.
LOCK_FILE = Path(__file__).resolve().parents[1] / "requirements.lock"


def locked_versions(path: Path = LOCK_FILE) -> dict[str, str]:
    """``{normalised name: version}`` of a pip constraints file (``name==version`` lines), {} when
    there is no such file."""
    if not path.is_file():
        return {}
    out = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        m = re.match(r"\s*([A-Za-z0-9._-]+)\s*==\s*([^\s;#]+)", line)
        if m:
            out[re.sub(r"[-_.]+", "-", m.group(1)).lower()] = m.group(2)
    return out


def _installed(name: str) -> str:
    """The version the Space gets: the lock's (one source with scripts/setup.sh), else the
    installed one."""
    locked = locked_versions().get(re.sub(r"[-_.]+", "-", name).lower())
    if locked:
        return locked
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError as exc:
        raise FileNotFoundError(f"{name} is not installed here; install justlmd[demo] first") from exc


def requirements(metadata: str) -> list[str]:
    """``requirements.txt`` lines from a wheel's METADATA: every ``Requires-Dist`` without a
    marker, and those of the ``demo`` extra, each pinned to the version of ``requirements.lock``
    (else the one installed here; a local version label such as torch's ``+cpu`` dropped: the
    index decides the build)."""
    msg = email.parser.Parser().parsestr(metadata)
    lines = [f"--extra-index-url {TORCH_INDEX}"]
    seen: set[str] = set()
    for req in msg.get_all("Requires-Dist") or []:
        spec, _, marker = req.partition(";")
        marker = marker.strip()
        if marker and not re.fullmatch(rf"""extra\s*==\s*["']{EXTRA}["']""", marker):
            continue
        spec = spec.strip()
        name = re.match(r"[A-Za-z0-9._-]+", spec).group(0)
        key = re.sub(r"[-_.]+", "-", name).lower()
        if key in seen:
            continue
        seen.add(key)
        lines.append(f"{name}=={_installed(name).split('+')[0]}")
    return lines


def space_readme(readme: str, gradio_version: str) -> tuple[str, str | None]:
    """``demo/README.md`` with ``sdk_version`` set to ``gradio_version``; also the version the
    file said when it said another one (else None)."""
    m = re.match(r"---\n(.*?)\n---\n", readme, re.S)
    if not m:
        raise ValueError("demo/README.md has no Space front matter (--- ... --- at the top)")
    front = m.group(1)
    for key in ("sdk", "app_file", "python_version", "sdk_version"):
        if not re.search(rf"^{key}:", front, re.M):
            raise ValueError(f"demo/README.md front matter has no '{key}:'")
    if not re.search(r"^sdk: gradio$", front, re.M):
        raise ValueError("demo/README.md front matter: sdk must be gradio")
    old = re.search(r"^sdk_version: *(\S+)", front, re.M).group(1)
    front = re.sub(r"^sdk_version: *\S+", f"sdk_version: {gradio_version}", front, flags=re.M)
    return f"---\n{front}\n---\n" + readme[m.end() :], (old if old != gradio_version else None)


def assemble(out: Path, wheel: Path, force: bool = False) -> Path:
    """Write the Space folder ``out`` from ``wheel``; returns ``out``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out}: not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise FileExistsError(f"--out {out}: not empty (pass --force to replace its contents)")
        for p in out.iterdir():
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        meta_name = next(n for n in names if n.endswith(".dist-info/METADATA"))
        metadata = zf.read(meta_name).decode("utf-8")
        for must in (
            "justlmd/pipelines/pretrained/lmd-synth-tiny/model_index.json",
            "justlmd/demo/README.md",
        ):
            if must not in names:
                raise ValueError(f"{wheel}: {must} is missing from the wheel")
        zf.extractall(out)
    readme, old = space_readme(
        (out / "justlmd" / "demo" / "README.md").read_text(encoding="utf-8"), _installed("gradio")
    )
    if old is not None:
        print(
            f"justlmd space: warning: demo/README.md says sdk_version {old}; the Space gets the locked "
            f"gradio {_installed('gradio')} (update demo/README.md)",
            file=sys.stderr,
        )
    (out / "README.md").write_text(readme, encoding="utf-8")
    (out / "app.py").write_text(APP_PY, encoding="utf-8")
    (out / "requirements.txt").write_text("\n".join(requirements(metadata)) + "\n", encoding="utf-8")
    (out / "packages.txt").write_text("\n".join(APT_PACKAGES) + "\n", encoding="utf-8")
    (out / ".gitattributes").write_text(GITATTRIBUTES, encoding="utf-8")
    return out


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if args.wheel:
        wheel = Path(args.wheel)
        if not wheel.is_file():
            raise FileNotFoundError(f"--wheel {wheel}: file not found")
        assemble(out, wheel, force=args.force)
    else:
        source = Path(args.source) if args.source else default_source()
        if source is None:
            raise FileNotFoundError(
                "no JustLMD source checkout found (this justlmd is not an editable install); "
                "pass --source DIR or --wheel FILE"
            )
        with tempfile.TemporaryDirectory(prefix="justlmd-wheel-") as tmp:
            assemble(out, build_wheel(source, Path(tmp)), force=args.force)
    print(f"Space folder written to {out} (start it with: cd {out} && python app.py)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m justlmd.demo.space", description=DESCRIPTION)
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError, RuntimeError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
