"""JustLMD data, in four parts:

* ``core`` — what every layer shares: the SMPL skeleton, rotations and forward kinematics, the
  151-d motion features and contacts (``motion``), the EasyMocap fit format (``easymocap``), music
  features and beats (``music``), timed lyrics (``lyrics``) and their encoder (``text_encoder``),
  the foot-contact lock, the pop guard (``pops``), the metrics, atomic file writes (``io_utils``);
* ``hub`` — the ``datasets`` builders (``builder``: JustLMD and LMD-Synth folders,
  ``aistpp_builder``), the Hub layout export and push, ``justlmd prepare``;
* ``ingest`` — readers of other releases into the JustLMD layout: a new song (``song``:
  ``justlmd ingest``), AIST++ (``aistpp``), the training music library (``music_library``);
* ``synth`` — LMD-Synth, the synthetic dance + music + lyrics generator.

``normalizer`` stays at the top: saved pipelines name ``justlmd.lmd_dataset.normalizer`` in
their ``model_index.json``, so that module path is part of the checkpoint format.

Submodules are imported on use (``from justlmd.lmd_dataset.core.motion import Motion``) so that
light commands do not pay for torch, librosa or datasets. The flat module paths of 0.1
(``justlmd.lmd_dataset.motion``, ``...builder``, ...) still import, as the same module objects
(:data:`MOVED`), with a ``DeprecationWarning``.
"""

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

__all__ = ["MOVED", "MotionNormalizer"]

# Old flat module name -> its module in the subpackages. (0.1's ``ingest`` module is now the
# ``ingest`` subpackage, whose names forward to ``ingest.song``.)
MOVED = {
    **{m: f"core.{m}" for m in (
        "skeleton", "rotations", "kinematics", "motion", "easymocap", "music", "lyrics", "text_encoder",
        "foot_lock", "pops", "metrics", "io_utils",
    )},
    "builder": "hub.builder", "aistpp_builder": "hub.aistpp_builder", "hub_export": "hub.export",
    "hub_push": "hub.push", "prepare": "hub.prepare",
    "aistpp": "ingest.aistpp", "music_library": "ingest.music_library",
    "synth.gestures": "core.gestures",
}  # fmt: skip


class _MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Answers ``import justlmd.lmd_dataset.<old name>`` with the module it moved to (one module
    object under both names, so patching either patches the code that runs)."""

    def __init__(self):
        self.specs = {}

    def find_spec(self, fullname, path=None, target=None):
        prefix, _, name = fullname.partition(".lmd_dataset.")
        if prefix != __name__.rpartition(".")[0] or name not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        new = MOVED[spec.name.partition(".lmd_dataset.")[2]]
        warnings.warn(
            f"{spec.name} moved to {__name__}.{new}; the old path will go in a later release",
            DeprecationWarning,
            stacklevel=2,
        )
        module = importlib.import_module(f"{__name__}.{new}")
        self.specs[module.__name__] = module.__spec__
        return module

    def exec_module(self, module):
        # Already executed under its new name; the import system has just set its __spec__ to the
        # old name's, which would break the module's own relative imports: put its own back.
        module.__spec__ = self.specs[module.__name__]


if not any(isinstance(f, _MovedModuleFinder) for f in sys.meta_path):
    sys.meta_path.append(_MovedModuleFinder())


def __getattr__(name: str):
    # diffusers' loader resolves components as ``getattr(import_module("lmd_dataset"), cls)``.
    if name == "MotionNormalizer":
        from .normalizer import MotionNormalizer

        return MotionNormalizer
    if name == "JustLMD":
        from .hub.builder import JustLMD

        return JustLMD
    raise AttributeError(name)
