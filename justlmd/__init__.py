"""JustLMD: music- and lyrics-driven 3D dance synthesis.

Everything is under this one namespace:

* ``justlmd.lmd_dataset`` — data, motion representation, music and lyrics features, metrics;
* ``justlmd.models`` — the denoiser, schedulers, sampling;
* ``justlmd.pipelines`` — ``LMDPipeline``, training, distillation, evaluation, exporters;
* ``justlmd.demo`` — the Gradio Space;
* ``justlmd.cli`` — the ``justlmd`` command line.

In a source checkout those packages are the folders ``lmd_dataset/``, ``models/``,
``pipelines/`` and ``demo/`` at the repository root, beside this one; an installed wheel holds
them inside ``justlmd/`` (``pyproject.toml`` maps them), so nothing else lands at the top level
of ``site-packages``.
"""

from pathlib import Path as _Path

__version__ = "0.1.0"

_here = _Path(__file__).resolve().parent
_root = _here.parent
# Source checkout (not an installed wheel): find the subpackages beside this folder.
if not (_here / "lmd_dataset").is_dir() and (_root / "lmd_dataset" / "__init__.py").is_file():
    __path__.append(str(_root))  # noqa: F821  (the package's own __path__)
del _Path, _here, _root
