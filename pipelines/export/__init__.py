"""Exporters for motions: MP4 video (``video.render_video``), BVH (``bvh.write_bvh`` /
``bvh.read_bvh``), animated glTF (``gltf.write_glb``); SMPL npz and EasyMocap JSON come from
``justlmd.lmd_dataset.core.motion.Motion.save_npz`` and ``justlmd.lmd_dataset.core.easymocap.write_smplfull``.

Submodules are imported on use so that e.g. BVH export does not import PIL or pygltflib.
"""

from ._common import check_destination  # noqa: E402  (light: os and pathlib only)

__all__ = ["check_destination"]
