"""Import the exported BVH and GLB into Blender (headless) and compare joint positions.

Skipped when ``blender`` is not on PATH (Debian: ``apt-get install blender``).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from justlmd.lmd_dataset.core.motion import Motion
from justlmd.lmd_dataset.core.skeleton import JOINT_NAMES, NUM_JOINTS
from justlmd.pipelines.export.bvh import write_bvh
from justlmd.pipelines.export.gltf import write_glb

BLENDER = shutil.which("blender")
pytestmark = pytest.mark.skipif(BLENDER is None, reason="blender is not installed")
FRAMES = (0, 13, 39)
MM = 1e-3


def make_dance(T: int, seed: int) -> Motion:
    """A smooth moving test motion with large joint rotations and a turning, travelling root."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None, None] / 30.0
    poses = 0.9 * np.sin(
        2 * np.pi * rng.uniform(0.3, 1.5, (NUM_JOINTS, 3)) * t + rng.uniform(0, 6.3, (NUM_JOINTS, 3))
    )
    poses[:, 0] *= 0.1
    poses[:, 0, 1] = 2 * np.pi * t[:, 0, 0] / 4.0
    ts = t[:, 0, 0]
    trans = np.stack(
        [0.6 * np.sin(2 * np.pi * ts / 3), 0.9 + 0.04 * np.sin(4 * np.pi * ts), 0.4 * np.cos(ts)], -1
    )
    return Motion(poses=poses.reshape(T, 72), trans=trans)


_BVH_SCRIPT = """
import builtins, json, sys
import addon_utils, bpy
src, out = sys.argv[sys.argv.index("--") + 1:][:2]
bpy.ops.wm.read_factory_settings(use_empty=True)
addon_utils.enable("io_anim_bvh")
import io_anim_bvh.import_bvh as ib
# Debian's Blender 3.4 runs on Python 3.11, where the importer's open(path, "rU") fails; "r" is
# what it means.
ib.open = lambda p, mode="r", *a, **k: builtins.open(p, mode.replace("U", ""), *a, **k)
bpy.ops.import_anim.bvh(filepath=src, global_scale=0.01, rotate_mode="NATIVE", use_fps_scale=False,
                        update_scene_fps=True, update_scene_duration=True)
arm = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
scene = bpy.context.scene
res = {"fps": scene.render.fps, "bones": len(arm.pose.bones), "frames": {}}
for k in FRAMES:
    scene.frame_set(k + 1)  # the importer starts at frame 1
    res["frames"][str(k)] = {b.name: list(arm.matrix_world @ b.head) for b in arm.pose.bones}
json.dump(res, open(out, "w"))
"""

_GLB_SCRIPT = """
import json, sys
argv = sys.argv[sys.argv.index("--") + 1:]
src, out, numpy_dir = argv[:3]
try:
    import numpy  # the glTF importer needs it
except ImportError:
    sys.path.append(numpy_dir)
    try:
        import numpy
    except Exception as exc:
        json.dump({"skip": f"Blender's Python has no usable numpy ({exc})"}, open(out, "w"))
        sys.exit(0)
import addon_utils, bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
addon_utils.enable("io_scene_gltf2")
scene = bpy.context.scene
scene.render.fps = 30
bpy.ops.import_scene.gltf(filepath=src)
res = {"objects": len(bpy.data.objects), "actions": len(bpy.data.actions), "frames": {}}
for k in FRAMES:
    scene.frame_set(k)  # glTF time t lands on frame t * fps
    bpy.context.view_layer.update()
    res["frames"][str(k)] = {o.name: list(o.matrix_world.translation) for o in bpy.data.objects}
json.dump(res, open(out, "w"))
"""


def _run_blender(script: str, tmp_path: Path, src: Path, *extra: str) -> dict:
    """Run ``script`` in headless Blender with argv ``-- src result.json *extra``; return the JSON."""
    path = tmp_path / "script.py"
    path.write_text(f"FRAMES = {FRAMES!r}\n" + script)
    out = tmp_path / "result.json"
    cmd = [BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(path)]
    proc = subprocess.run(
        [*cmd, "--", str(src), str(out), *extra],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0 and out.exists(), proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(out.read_text())


def _blender_to_world(p: np.ndarray) -> np.ndarray:
    # both importers convert y-up to Blender's z-up: (x, y, z) -> (x, -z, y)
    return np.stack([p[:, 0], p[:, 2], -p[:, 1]], -1)


def test_blender_imports_bvh(tmp_path: Path) -> None:
    m = make_dance(40, seed=3)
    src = write_bvh(tmp_path / "d.bvh", m)
    res = _run_blender(_BVH_SCRIPT, tmp_path, src)
    assert res["fps"] == 30 and res["bones"] == 24
    ref = m.joints()
    for k in FRAMES:
        frame = res["frames"][str(k)]
        pos = _blender_to_world(np.array([frame[n] for n in JOINT_NAMES]))
        assert np.abs(pos - ref[k]).max() < MM, f"frame {k}"


def test_blender_imports_glb(tmp_path: Path) -> None:
    m = make_dance(40, seed=4)
    src = write_glb(tmp_path / "d.glb", m)
    res = _run_blender(_GLB_SCRIPT, tmp_path, src, str(Path(np.__file__).resolve().parents[1]))
    if "skip" in res:
        pytest.skip(res["skip"])
    assert res["objects"] == 50 and res["actions"] >= 1
    ref = m.joints()
    for k in FRAMES:
        frame = res["frames"][str(k)]
        pos = _blender_to_world(np.array([frame[n] for n in JOINT_NAMES]))
        assert np.abs(pos - ref[k]).max() < MM, f"frame {k}"
