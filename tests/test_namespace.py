"""One ``justlmd`` namespace: what ``pip install`` puts on the path, folders saved before it,
diffusers' own loading, and the direction of every import inside the package."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BUNDLED = REPO / "pipelines" / "pretrained" / "lmd-synth-tiny"
LAYERS = ["lmd_dataset", "models", "pipelines", "demo"]  # each may import only those before it


def test_subpackages_are_the_repository_folders():
    import justlmd.lmd_dataset.core.motion as motion
    import justlmd.pipelines.pipeline_lmd as pl

    assert Path(motion.__file__).resolve() == REPO / "lmd_dataset" / "core" / "motion.py"
    assert Path(pl.__file__).resolve() == REPO / "pipelines" / "pipeline_lmd.py"
    for name in ("lmd_dataset", "models", "pipelines", "demo"):
        assert name not in sys.modules, f"a top-level '{name}' module was imported"


def _legacy_copy(tmp_path: Path) -> Path:
    """The bundled folder as saved before the namespace: components named ``models.denoiser`` /
    ``lmd_dataset.normalizer``, a plain ``_class_name`` and no ``lmd_pipeline.py``."""
    old = tmp_path / "old-model"
    shutil.copytree(BUNDLED, old)
    (old / "lmd_pipeline.py").unlink()
    cfg = json.loads((old / "model_index.json").read_text())
    cfg["_class_name"] = "LMDPipeline"
    for k, v in cfg.items():
        if isinstance(v, list) and v and isinstance(v[0], str) and v[0].startswith("justlmd."):
            cfg[k] = [v[0].removeprefix("justlmd."), v[1]]
    (old / "model_index.json").write_text(json.dumps(cfg))
    return old


def test_folders_saved_before_the_namespace_still_load(tmp_path):
    import torch

    from justlmd.pipelines import LMDPipeline

    old = _legacy_copy(tmp_path)
    assert json.loads((old / "model_index.json").read_text())["denoiser"][0] == "models.denoiser"
    a = LMDPipeline.from_pretrained(str(old))
    b = LMDPipeline.from_pretrained(str(BUNDLED))
    for p, q in zip(a.denoiser.parameters(), b.denoiser.parameters()):
        assert torch.equal(p, q)
    # The legacy names were only borrowed for the load.
    assert "models.denoiser" not in sys.modules and "lmd_dataset.normalizer" not in sys.modules
    # Saving it again writes the new layout.
    a.save_pretrained(tmp_path / "resaved")
    cfg = json.loads((tmp_path / "resaved" / "model_index.json").read_text())
    assert cfg["denoiser"] == ["justlmd.models.denoiser", "LMDDenoiser"]
    assert cfg["_class_name"] == ["lmd_pipeline", "LMDPipeline"]
    # The normaliser's module path is part of the format: the lmd_dataset subpackages did not move it.
    assert (
        cfg["normalizer"] == cfg["music_normalizer"] == ["justlmd.lmd_dataset.normalizer", "MotionNormalizer"]
    )


def test_flat_lmd_dataset_module_paths_still_import_as_the_moved_modules():
    import importlib

    from justlmd.lmd_dataset import MOVED

    for old, new in MOVED.items():
        a = importlib.import_module(f"justlmd.lmd_dataset.{old}")
        b = importlib.import_module(f"justlmd.lmd_dataset.{new}")
        assert a is b, old  # one module object: patching the old name patches the running code
    from justlmd.lmd_dataset.ingest import ingest_song
    from justlmd.lmd_dataset.ingest.song import ingest_song as moved

    assert ingest_song is moved  # 0.1's ingest module is the subpackage now
    # Importing an old path says where it went.
    code = (
        "import warnings; warnings.simplefilter('error'); "
        "import justlmd.lmd_dataset.core.music; import justlmd.lmd_dataset.music"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert run.returncode != 0 and "moved to justlmd.lmd_dataset.core.music" in run.stderr


def test_diffusion_pipeline_from_pretrained_returns_an_lmd_pipeline(tmp_path):
    from diffusers import DiffusionPipeline

    from justlmd.pipelines import LMDPipeline

    pipe = DiffusionPipeline.from_pretrained(str(BUNDLED), trust_remote_code=True)
    assert type(pipe) is LMDPipeline
    # A folder copied elsewhere works the same (its code is an import of the installed package).
    copy = tmp_path / "elsewhere"
    shutil.copytree(BUNDLED, copy)
    assert type(DiffusionPipeline.from_pretrained(str(copy), trust_remote_code=True)) is LMDPipeline
    # diffusers itself asks before running any code a folder carries.
    with pytest.raises(ValueError, match="trust_remote_code"):
        DiffusionPipeline.from_pretrained(str(copy))


def test_a_changed_pipeline_file_is_not_run_without_trust(tmp_path):
    from justlmd.pipelines import LMDPipeline

    copy = tmp_path / "tampered"
    shutil.copytree(BUNDLED, copy)
    (copy / "lmd_pipeline.py").write_text("import os\nos.environ['PWNED'] = '1'\n")
    with pytest.raises(ValueError, match="not the file JustLMD writes"):
        LMDPipeline.from_pretrained(str(copy))
    assert "PWNED" not in os.environ


def _imports(path: Path, package: str) -> set[str]:
    """Absolute module names imported anywhere in a file (function-level imports too)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
                names.add(mod)
                names.update(f"{mod}.{a.name}" for a in node.names)
            elif node.module:
                names.add(node.module)
                names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def _module_graph() -> dict[str, set[str]]:
    modules: dict[str, Path] = {}
    for layer in LAYERS:
        for f in (REPO / layer).rglob("*.py"):
            rel = f.relative_to(REPO).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules["justlmd." + ".".join(parts)] = f
    graph = {}
    for mod, f in modules.items():
        pkg = mod if f.name == "__init__.py" else mod.rsplit(".", 1)[0]
        deps = {n for n in _imports(f, pkg) if n in modules and n != mod}
        graph[mod] = deps
    return graph


def test_dependencies_point_one_way_and_form_no_cycle():
    graph = _module_graph()
    order = {name: i for i, name in enumerate(LAYERS)}
    upward = [
        (m, d) for m, deps in graph.items() for d in deps if order[d.split(".")[1]] > order[m.split(".")[1]]
    ]
    assert not upward, f"imports pointing up the stack demo -> pipelines -> models -> lmd_dataset: {upward}"

    # No cycle between modules (a package's __init__ re-exporting its own modules is not one).
    def is_reexport(a: str, b: str) -> bool:
        return b.startswith(a + ".")

    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if is_reexport(m, d):
                continue
            if state.get(d) == 1:
                cycle = stack[stack.index(d) :] + [d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def _imports_across_packages():
    """``(file:line, importing package folder, imported module path, names)`` for every
    ``from X import ...`` of the package's own modules whose target lies in another folder."""
    found = []
    for layer in LAYERS:
        for f in sorted((REPO / layer).rglob("*.py")):
            if "pretrained" in f.parts:
                continue
            here = f.parent.relative_to(REPO)
            for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
                if not isinstance(node, ast.ImportFrom):
                    continue
                if node.level:
                    base = f.parent
                    for _ in range(node.level - 1):
                        base = base.parent
                    target = (base / (node.module or "").replace(".", "/")).relative_to(REPO)
                elif (node.module or "").startswith("justlmd."):
                    target = Path(node.module.removeprefix("justlmd.").replace(".", "/"))
                else:
                    continue
                folder = target if (REPO / target).is_dir() else target.parent
                if folder != here:
                    found.append(
                        (f"{f.relative_to(REPO)}:{node.lineno}", here, target, [a.name for a in node.names])
                    )
    return found


def test_no_function_in_the_package_is_over_100_lines():
    # Lines of code from the signature to the end, its docstring not counted: a long function is
    # one that does many things, and documenting the arguments well must not count against it.
    long = []
    for layer in LAYERS:
        for f in sorted((REPO / layer).rglob("*.py")):
            if "pretrained" in f.parts:
                continue
            for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
                if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    continue
                n = node.end_lineno - node.lineno + 1
                first = node.body[0]
                if (
                    isinstance(first, ast.Expr)
                    and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)
                ):
                    n -= first.end_lineno - first.lineno + 1
                if n > 100:
                    long.append(f"{f.relative_to(REPO)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, f"functions over 100 lines (split them into named steps): {long}"


def test_no_private_name_or_module_is_imported_from_another_package():
    private = [
        (where, str(target), names)
        for where, _, target, names in _imports_across_packages()
        if any(part.startswith("_") and part != "__init__" for part in target.parts)
        or any(n.startswith("_") for n in names)
    ]
    assert not private, f"private names or modules imported across packages: {private}"


def test_the_demo_uses_only_the_pipeline_layers_public_modules():
    # The demo may use what a user would: justlmd.pipelines and its documented public modules.
    public = {"pipelines", "pipelines/pipeline_lmd", "pipelines/editing", "pipelines/outputs", "pipelines/export",
              "pipelines/export/video", "pipelines/export/bvh", "pipelines/export/gltf", "pipelines/bundled",
              "pipelines/threads", "pipelines/defaults"}  # fmt: skip
    used = {
        (where, str(target))
        for where, here, target, _ in _imports_across_packages()
        if here.parts[0] == "demo" and target.parts[0] == "pipelines"
    }
    assert not {u for u in used if u[1] not in public}, sorted(u for u in used if u[1] not in public)


@pytest.mark.slow
def test_the_wheel_installs_only_the_justlmd_namespace(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(REPO)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    wheel = next(tmp_path.glob("justlmd-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert tops == {"justlmd"}, tops
    for must in (
        "justlmd/pipelines/pipeline_lmd.py",
        "justlmd/lmd_dataset/synth/__init__.py",
        "justlmd/pipelines/pretrained/lmd-synth-tiny/model_index.json",
        "justlmd/pipelines/pretrained/lmd-synth-tiny/denoiser/diffusion_pytorch_model.safetensors",
        "justlmd/demo/examples/examples.json",
        "justlmd/pipelines/configs/lmd_synth2_tiny.yaml",
    ):
        assert must in names, must
    # Installed (unpacked without the repository on the path), the library imports and finds its
    # bundled model under justlmd/.
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = (
        "import sys, justlmd, justlmd.pipelines.bundled as g; "
        "assert 'lmd_dataset' not in sys.modules; "
        "print(justlmd.__path__[0]); print(g.default_model_path())"
    )
    env = {**os.environ, "PYTHONPATH": str(site), "HF_HUB_OFFLINE": "1"}
    # From a folder outside the repository with the unpacked wheel first on the path (the
    # editable install's finder only answers what the path does not).
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    first, model = run.stdout.split()[:2]
    assert Path(first).resolve() == (site / "justlmd").resolve()
    assert Path(model).resolve().is_relative_to((site / "justlmd").resolve())
