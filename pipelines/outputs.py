"""``LMDPipelineOutput``, what ``LMDPipeline.__call__`` returns (also ``justlmd.pipelines.LMDPipelineOutput``
and ``justlmd.pipelines.pipeline_lmd.LMDPipelineOutput``).

Its own module so :mod:`justlmd.pipelines.editing` can recognise a pipeline output without
importing the pipeline, which imports the editing code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from diffusers.utils import BaseOutput

from justlmd.lmd_dataset.core.lyrics import LyricLine
from justlmd.lmd_dataset.core.motion import Motion


@dataclass
class LMDPipelineOutput(BaseOutput):
    """Generated dances (N = number of dances, T = frames at ``fps``).

    Attributes:
        poses: (N, T, 72) SMPL axis-angle, joint 0 = global orientation, y-up world.
        trans: (N, T, 3) pelvis position, metres, ground at y = 0.
        joints: (N, T, 24, 3) joint positions, metres.
        features: (N, T, 151) motion features (de-normalised); after the foot lock when it is on
            (``foot_lock=True`` and output_type other than "features": the locked leg rotations,
            the predicted contacts), so the SMPL fields decode exactly these features.
        fps: frames per second (30).
        lyrics: the lyric lines used, times in seconds on the audio's clock.
        start: audio time (s) of frame 0.
        beats: the music beats the model heard in the excerpt (the beat column of its music
            features), seconds on the audio's clock, ``(B,)`` float64.
    """

    poses: np.ndarray | torch.Tensor | None
    trans: np.ndarray | torch.Tensor | None
    joints: np.ndarray | torch.Tensor | None
    features: np.ndarray | torch.Tensor | None
    fps: float
    lyrics: list[LyricLine]
    start: float = 0.0
    beats: np.ndarray | None = None

    def motion(self, index: int = 0) -> Motion:
        """Dance ``index`` as a :class:`justlmd.lmd_dataset.core.motion.Motion` (for the exporters)."""
        if self.poses is None or self.trans is None:
            raise ValueError("this output holds no SMPL parameters (output_type 'joints' or 'features')")
        p, t = self.poses[index], self.trans[index]
        if isinstance(p, torch.Tensor):
            p, t = p.cpu().numpy(), t.cpu().numpy()
        return Motion(poses=p, trans=t, fps=self.fps)


def npz_metadata(result, index: int = 0, **settings) -> dict:
    """What the exporters and a later edit need from a generation, for ``Motion.save_npz``:
    ``audio_start`` (song time of frame 0, seconds), ``duration`` (seconds), ``fps`` and the
    ``lyrics`` used (song time), plus ``settings`` (model, seed, steps, ...)."""
    frames = int(result.poses[index].shape[0]) if result.poses is not None else 0
    return {
        "audio_start": float(result.start),
        "duration": frames / float(result.fps),
        "fps": float(result.fps),
        "lyrics": [ln.to_dict() for ln in result.lyrics],
        **settings,
    }
