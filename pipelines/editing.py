"""Editing dances: what to keep of a known motion, and the known motion itself.

``LMDPipeline(..., motion=known, motion_mask=mask)`` generates a dance that keeps the masked part
of ``known`` exactly and generates the rest to the music and lyrics (in-betweening, body-part
conditioning, re-dancing a span); ``continue_from=`` continues an earlier dance without a seam.

The mask lives in the 151-d feature space of :mod:`justlmd.lmd_dataset.core.motion`: a ``(T, 151)`` bool
array, True = keep the known value (a ``(T,)`` array keeps whole frames). Channel layout::

    0:4     foot contacts (l_ankle, r_ankle, l_foot, r_foot)
    4:7     root position (pelvis, metres, y-up)
    7:151   6-D rotations, joint j at 7 + 6 j : 13 + 6 j (joint 0 = pelvis global orientation)

The named masks below are :class:`EditMask` objects: they know their channels and resolve to a
``(T, 151)`` array once the number of frames is known; combine them with ``|`` (keep either),
``&`` (keep both) and ``~`` (generate what the mask would keep)::

    keep_frames(0, 90)                          # in-betweening / continuation: frames 0-89
    keep_joints("upper_body")                   # re-dance the legs, keep the upper body
    keep_joints("lower_body") | keep_frames(0, 30)
    redance(10.0, 15.0)                         # everything except seconds 10-15 of the motion

What each named body part keeps (SMPL joint names, :data:`justlmd.lmd_dataset.core.skeleton.JOINT_NAMES`):

* ``"upper_body"``: the local rotations of spine1-3, neck, head, both collars, shoulders,
  elbows, wrists and hands. The pelvis is not part of it (it carries the legs), so the kept upper
  body rides on the newly generated hips: it matches the known motion in the pelvis frame; add
  ``keep_root_path(orientation=True)`` to keep it in the world as well.
* ``"lower_body"``: the root position, the pelvis orientation, the local rotations of both hips,
  knees, ankles and feet, and the 4 foot contacts: the legs and feet match in the world.
* ``"legs"``: hips, knees, ankles and feet (local rotations only).
* ``"arms"``: collars, shoulders, elbows, wrists, hands.
* ``"head"``: neck and head.
* a list of joint names: those joints' local rotations (contacts and root are never implied).

:func:`keep_root_path` keeps the root position (all three axes, or ``axes="xz"`` for the floor
path only) and, with ``orientation=True``, the pelvis orientation (the facing).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from justlmd.lmd_dataset.core.motion import CONTACT_SLICE, MOTION_DIM, ROOT_SLICE, Motion, read_npz_metadata
from justlmd.lmd_dataset.core.skeleton import FPS, JOINT_NAMES

__all__ = [
    "BODY_PARTS",
    "EditMask",
    "KnownMotion",
    "joint_channels",
    "keep_all",
    "keep_frames",
    "keep_joints",
    "keep_root_path",
    "keep_seconds",
    "load_known_motion",
    "redance",
    "resolve_mask",
]

_J = {name: i for i, name in enumerate(JOINT_NAMES)}
#: Named body parts -> SMPL joint names (what :func:`keep_joints` keeps; see the module docstring).
BODY_PARTS: dict[str, tuple[str, ...]] = {
    "upper_body": (
        "spine1", "spine2", "spine3", "neck", "head", "l_collar", "r_collar", "l_shoulder", "r_shoulder",
        "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_hand", "r_hand",
    ),
    "lower_body": ("pelvis", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle", "l_foot", "r_foot"),
    "legs": ("l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle", "l_foot", "r_foot"),
    "arms": ("l_collar", "r_collar", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
             "l_hand", "r_hand"),
    "head": ("neck", "head"),
}  # fmt: skip
_ALIASES = {k.replace("_", "-"): k for k in BODY_PARTS} | {k.replace("_", ""): k for k in BODY_PARTS}


def joint_channels(joint: int | str) -> slice:
    """The 6 rotation channels of a joint (index or SMPL name): ``7 + 6 j : 13 + 6 j``."""
    j = _J[joint] if isinstance(joint, str) else int(joint)
    if not 0 <= j < len(JOINT_NAMES):
        raise ValueError(f"joint index must be in [0, {len(JOINT_NAMES)}), got {joint}")
    return slice(7 + 6 * j, 13 + 6 * j)


@dataclass(frozen=True)
class EditMask:
    """A named keep-mask that resolves to ``(T, 151)`` bool once ``T`` is known.

    Attributes:
        description: what it keeps, e.g. ``"keep_frames(0, 90) | keep_joints('upper_body')"``.
        fn: ``num_frames -> (num_frames, 151) bool`` (raises ValueError naming the mask when it
            does not fit the motion, e.g. frames past its end).
    """

    description: str
    fn: Callable[[int], np.ndarray] = field(repr=False)

    def resolve(self, num_frames: int) -> np.ndarray:
        """``(num_frames, 151)`` bool, True = keep the known value."""
        m = np.asarray(self.fn(int(num_frames)), dtype=bool)
        return np.broadcast_to(m, (int(num_frames), MOTION_DIM)).copy()

    def __or__(self, other: EditMask) -> EditMask:
        other = _as_edit_mask(other)
        return EditMask(
            f"({self.description} | {other.description})", lambda n: self.resolve(n) | other.resolve(n)
        )

    def __and__(self, other: EditMask) -> EditMask:
        other = _as_edit_mask(other)
        return EditMask(
            f"({self.description} & {other.description})", lambda n: self.resolve(n) & other.resolve(n)
        )

    def __invert__(self) -> EditMask:
        return EditMask(f"~{self.description}", lambda n: ~self.resolve(n))

    def __str__(self) -> str:
        return self.description


def _as_edit_mask(x) -> EditMask:
    if not isinstance(x, EditMask):
        raise TypeError(
            f"masks combine with other EditMasks (keep_frames, keep_joints, ...), got {type(x).__name__}"
        )
    return x


def keep_all() -> EditMask:
    """Keep every channel of every frame."""
    return EditMask("keep_all()", lambda n: np.ones((n, MOTION_DIM), bool))


def keep_frames(start: int, end: int | None = None) -> EditMask:
    """Keep whole frames ``[start, end)`` (all 151 channels; frame indices of the motion, 30 fps;
    negative values count from the end as in Python; ``end=None``: to the last frame)."""
    for name, v in (("start", start), ("end", end)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | np.integer)):
            raise TypeError(f"keep_frames: {name} must be a whole number of frames, got {v!r}")
    desc = f"keep_frames({start}, {end})"

    def fn(n: int) -> np.ndarray:
        s = start + n if start < 0 else start
        e = n if end is None else (end + n if end < 0 else end)
        if not 0 <= s < e <= n:
            raise ValueError(f"motion_mask {desc}: frames [{s}, {e}) are not inside the motion's {n} frames")
        m = np.zeros((n, MOTION_DIM), bool)
        m[s:e] = True
        return m

    return EditMask(desc, fn)


def _frame_of(seconds: float, name: str) -> int:
    if isinstance(seconds, bool) or not isinstance(seconds, int | float) or not math.isfinite(seconds):
        raise ValueError(f"{name} must be a finite number of seconds, got {seconds!r}")
    return int(round(float(seconds) * FPS))


def keep_seconds(t0: float, t1: float) -> EditMask:
    """Keep whole frames from ``t0`` to ``t1`` seconds after the motion's first frame
    (``round(t * 30)``)."""
    f0, f1 = _frame_of(t0, "t0"), _frame_of(t1, "t1")
    if f1 <= f0:
        raise ValueError(f"keep_seconds: t1 ({t1}) must be after t0 ({t0}) by at least a frame")
    m = keep_frames(f0, f1)
    return EditMask(f"keep_seconds({t0:g}, {t1:g})", m.fn)


def redance(t0: float, t1: float) -> EditMask:
    """Keep everything except seconds ``[t0, t1)`` after the motion's first frame: that span is
    danced anew (``~keep_seconds(t0, t1)``)."""
    m = ~keep_seconds(t0, t1)
    return EditMask(f"redance({t0:g}, {t1:g})", m.fn)


def _joint_indices(joints: str | Sequence[str]) -> tuple[list[int], str]:
    if isinstance(joints, str):
        key = _ALIASES.get(joints, joints)
        if key in BODY_PARTS:
            return [_J[n] for n in BODY_PARTS[key]], key
        names = [joints]
    else:
        names = list(joints)
        if not names:
            raise ValueError("keep_joints: give a body part or at least one joint name")
    unknown = [n for n in names if n not in _J]
    if unknown:
        raise ValueError(
            f"keep_joints: unknown joint or body part {', '.join(map(repr, unknown))}; body parts: "
            f"{', '.join(BODY_PARTS)}; SMPL joints: {', '.join(JOINT_NAMES)}"
        )
    return [_J[n] for n in names], "custom"


def keep_joints(joints: str | Sequence[str]) -> EditMask:
    """Keep body parts on every frame: a name of :data:`BODY_PARTS` (``"upper_body"``,
    ``"lower_body"``, ``"legs"``, ``"arms"``, ``"head"``; ``"upper-body"`` works too) or a list of
    SMPL joint names. Keeps those joints' 6 rotation channels; ``"lower_body"`` also keeps the
    root position and the foot contacts (module docstring)."""
    idx, part = _joint_indices(joints)
    cols = np.zeros(MOTION_DIM, bool)
    for j in idx:
        cols[joint_channels(j)] = True
    if part == "lower_body":
        cols[ROOT_SLICE] = True
        cols[CONTACT_SLICE] = True
    if part != "custom":
        desc = f"keep_joints({part!r})"
    else:
        desc = f"keep_joints({joints!r})" if isinstance(joints, str) else f"keep_joints({list(joints)!r})"
    return EditMask(desc, lambda n: np.broadcast_to(cols, (n, MOTION_DIM)))


def keep_root_path(orientation: bool = False, axes: str = "xyz") -> EditMask:
    """Follow a given trajectory: keep the root (pelvis) position on every frame, the ``axes``
    of it (``"xyz"``, or ``"xz"`` for the path on the floor and a free height), and with
    ``orientation=True`` also the pelvis orientation (joint 0's rotation: the facing)."""
    if not axes or any(a not in "xyz" for a in axes) or len(set(axes)) != len(axes):
        raise ValueError(f"keep_root_path: axes must be some of 'x', 'y', 'z', got {axes!r}")
    cols = np.zeros(MOTION_DIM, bool)
    for a in axes:
        cols[ROOT_SLICE.start + "xyz".index(a)] = True
    if orientation:
        cols[joint_channels(0)] = True
    return EditMask(
        f"keep_root_path(orientation={orientation}, axes={axes!r})",
        lambda n: np.broadcast_to(cols, (n, MOTION_DIM)),
    )


def resolve_mask(mask, num_frames: int, name: str = "motion_mask") -> np.ndarray:
    """Any mask -> ``(num_frames, 151)`` bool (True = keep).

    Accepts an :class:`EditMask`, or a bool array / tensor of shape ``(T, 151)``, ``(T,)`` or
    ``(T, 1)`` (whole frames) or ``(151,)`` (the same channels on every frame). ValueError naming
    ``name`` for another shape, a non-bool array with values other than 0/1, or a mask that
    keeps nothing.
    """
    if isinstance(mask, EditMask):
        m = mask.resolve(num_frames)
    else:
        if isinstance(mask, torch.Tensor):
            mask = mask.detach().cpu().numpy()
        if not isinstance(mask, np.ndarray | list | tuple):
            raise TypeError(
                f"{name} must be an EditMask (keep_frames, keep_joints, ...) or a bool array, got "
                f"{type(mask).__name__}"
            )
        a = np.asarray(mask)
        if a.dtype != bool:
            if a.dtype.kind not in "iuf" or not np.isin(a, (0, 1)).all():
                raise ValueError(f"{name} must be a bool (or 0/1) array, got dtype {a.dtype}")
            a = a.astype(bool)
        if a.shape in ((num_frames,), (num_frames, 1)):
            a = a.reshape(num_frames, 1)
        elif a.shape not in ((num_frames, MOTION_DIM), (MOTION_DIM,)):
            raise ValueError(
                f"{name} has shape {a.shape}; for a motion of {num_frames} frames it must be "
                f"({num_frames}, {MOTION_DIM}) (frames x features), ({num_frames},) (whole frames) or "
                f"({MOTION_DIM},) (the same features on every frame)"
            )
        m = np.broadcast_to(a, (num_frames, MOTION_DIM)).copy()
    if not m.any():
        raise ValueError(f"{name} keeps nothing: leave motion= out to generate freely")
    return m


@dataclass
class KnownMotion:
    """A known motion coerced for editing.

    Attributes:
        features: ``(T, 151)`` float32 de-normalised features (:mod:`justlmd.lmd_dataset.core.motion`).
        source: what it came from, for messages.
        start: song time (s) of its frame 0 when known (an ``LMDPipelineOutput`` or an npz written
            by ``justlmd generate``), else None.
        metadata: the npz's ``justlmd_metadata`` (``{}`` otherwise).
        motion: the :class:`Motion` it was read from (a file or a ``Motion``), else None.
    """

    features: np.ndarray
    source: str
    start: float | None = None
    metadata: dict = field(default_factory=dict)
    motion: Motion | None = field(default=None, repr=False)

    @property
    def num_frames(self) -> int:
        return int(self.features.shape[0])

    @property
    def end(self) -> float | None:
        """Song time (s) just after its last frame, when ``start`` is known."""
        return None if self.start is None else self.start + self.num_frames / FPS


def _check_fps(fps: float, name: str, source: str) -> None:
    if abs(float(fps) - FPS) > 1e-3:
        raise ValueError(
            f"{name}: {source} is at {float(fps):g} fps; the model dances at {FPS} fps: resample the "
            f"motion to {FPS} fps first"
        )


def _from_path(path: Path, name: str) -> KnownMotion:
    if not path.is_file():
        raise FileNotFoundError(f"{name}: motion file not found: {path}")
    suffix = path.suffix.lower()
    meta: dict = {}
    try:
        if suffix == ".bvh":
            import warnings

            from .export.bvh import read_bvh

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # rest offsets of another body: still the SMPL tree
                motion = read_bvh(path).to_motion()
        elif suffix in (".npz", ".json"):
            motion = Motion.load(path)
            if suffix == ".npz":
                meta = read_npz_metadata(path)
        else:
            raise ValueError(
                f"{path}: expected a .npz (AIST++ keys), .bvh (SMPL skeleton) or EasyMocap .json"
            )
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from exc
    _check_fps(motion.fps, name, str(path))
    start = meta.get("audio_start")
    start = float(start) if isinstance(start, int | float) and math.isfinite(start) else None
    return KnownMotion(motion.features(), str(path), start, meta, motion)


def load_known_motion(motion, name: str = "motion") -> KnownMotion:
    """Coerce a known motion to ``(T, 151)`` float32 features at 30 fps.

    Accepts a :class:`justlmd.lmd_dataset.core.motion.Motion`; an ``LMDPipelineOutput`` (its first dance, and
    the song time it starts at); ``(poses (T, 72), trans (T, 3))`` SMPL axis-angle and metres, or
    a dict with ``poses``/``trans`` (or ``smpl_poses``/``smpl_trans``); ``(T, 151)`` features
    (numpy or torch, de-normalised); or a path to an ``.npz`` (AIST++ keys; the metadata of
    ``justlmd generate`` gives its song time), a ``.bvh`` with the SMPL 24-joint skeleton, or an
    EasyMocap ``.json``.

    Raises:
        ValueError (FileNotFoundError for a missing file), message starting with ``name``: another
        fps, NaN / inf values (with the first bad frame), a wrong shape, a BVH with another
        skeleton, an unreadable file.
    """
    from .outputs import LMDPipelineOutput

    if isinstance(motion, str | os.PathLike):
        return _from_path(Path(motion), name)
    start = None
    if isinstance(motion, LMDPipelineOutput):
        fps, start = motion.fps, float(motion.start)
        source = "the pipeline output"
        if motion.features is not None:
            feats = motion.features[0]
        elif motion.poses is not None:
            m = motion.motion(0)
            feats = m.features()
        else:
            raise ValueError(f"{name}: this pipeline output holds no motion (output_type 'joints')")
        _check_fps(fps, name, source)
        motion = feats.detach().cpu().numpy() if isinstance(feats, torch.Tensor) else feats
    if isinstance(motion, dict):
        keys = ("poses", "trans") if "poses" in motion else ("smpl_poses", "smpl_trans")
        if keys[0] not in motion or keys[1] not in motion:
            raise ValueError(
                f"{name}: a dict needs the keys 'poses' and 'trans' (or 'smpl_poses'/'smpl_trans')"
            )
        motion = (motion[keys[0]], motion[keys[1]])
    if isinstance(motion, tuple) and len(motion) == 2:
        p, t = (x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x) for x in motion)
        try:
            motion = Motion(p.reshape(p.shape[0], -1) if p.ndim == 3 else p, t)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from exc
    if isinstance(motion, Motion):
        _check_fps(motion.fps, name, "the Motion")
        return KnownMotion(motion.features(), "the Motion", start, motion=motion)
    if isinstance(motion, torch.Tensor):
        motion = motion.detach().cpu().float().numpy()
    if not isinstance(motion, np.ndarray):
        raise TypeError(
            f"{name} must be a Motion, (poses, trans), (T, 151) features, an LMDPipelineOutput or a "
            f"path to .npz/.bvh, got {type(motion).__name__}"
        )
    f = np.asarray(motion, dtype=np.float32)
    if f.ndim != 2 or f.shape[1] != MOTION_DIM:
        raise ValueError(
            f"{name} as an array must be (T, {MOTION_DIM}) motion features, got shape {f.shape} "
            "(SMPL parameters go in as (poses, trans))"
        )
    if f.shape[0] == 0:
        raise ValueError(f"{name} has no frames")
    bad = ~np.isfinite(f).all(axis=1)
    if bad.any():
        raise ValueError(f"{name} is not finite (NaN or inf) at frame {int(np.argmax(bad))}")
    return KnownMotion(f.copy(), "the features" if start is None else "the pipeline output", start)


#: Frames over which the generated side of a kept/generated border is pulled to the kept side.
BORDER_FRAMES = 15


def border_fade(
    keep: torch.Tensor,
    offset: torch.Tensor,
    frames: int = BORDER_FRAMES,
    offset_after: torch.Tensor | None = None,
) -> torch.Tensor:
    """The correction that meets a kept span at its borders, for the generated entries.

    Inpainting by replacement alone leaves a step where a kept span meets a generated one: the
    model's x0 on the generated side follows *its own* guess of the kept side, not the given
    motion. ``offset`` is what to add where the generated side meets a kept frame, e.g.
    ``known - x0_pred`` (what the model got wrong about the kept entries). Each generated entry
    gets the offset of the nearest kept frame of the same channel before it (``offset_after``,
    default ``offset``: used for the generated frames *after* a kept span) and after it
    (``offset``), faded out by a smoothstep over ``frames`` frames (weights summing to at most 1),
    so the generated motion keeps the model's shape and meets the kept values. Channels kept on
    every frame or on none (joint masks, ``keep_root_path``) get no correction.

    Args:
        keep: ``(B or 1, T, C)`` bool.
        offset, offset_after: ``(B, T, C)`` float, read on kept entries.
        frames: fade length in frames (30 fps).

    Returns:
        ``(B, T, C)`` correction, zero on kept entries and beyond ``frames`` of any kept frame.
    """
    b, n, c = offset.shape
    after = offset if offset_after is None else offset_after
    k = keep.expand(b, n, c)
    t = torch.arange(n, device=offset.device).view(1, n, 1).expand(b, n, c)
    left = torch.where(k, t, torch.full_like(t, -1)).cummax(dim=1).values
    right = torch.where(k, t, torch.full_like(t, n)).flip(1).cummin(dim=1).values.flip(1)
    weights, values = [], []
    for idx, valid, off in ((left, left >= 0, after), (right, right < n, offset)):
        dist = (t - idx).abs().to(offset.dtype)
        x = (1.0 - (dist - 1.0) / float(frames)).clamp(0.0, 1.0)
        weights.append(x * x * (3.0 - 2.0 * x) * valid)
        values.append(off.gather(1, idx.clamp(0, n - 1)))
    total = (weights[0] + weights[1]).clamp(min=1.0)
    out = (weights[0] * values[0] + weights[1] * values[1]) / total
    return torch.where(k, torch.zeros_like(out), out)


def stitch_borders(
    x: torch.Tensor, keep: torch.Tensor, known: torch.Tensor, frames: int = BORDER_FRAMES
) -> torch.Tensor:
    """Close what is left of the step at kept/generated borders of the final motion.

    At a border between generated frame ``g`` and kept frame ``k`` (adjacent, same channel), the
    generated side is shifted so that it arrives at the kept value with the mean of the two sides'
    velocities (``x[g] = known[k] -/+ v``), the shift faded out over ``frames`` generated frames
    (:func:`border_fade`). Kept entries are returned unchanged (exactly ``known``).

    Args:
        x: ``(B, T, C)`` motion features (kept entries already ``known``).
        keep: ``(B or 1, T, C)`` bool.
        known: ``(B or 1, T, C)``.
    """
    b, n, c = x.shape
    k = keep.expand(b, n, c)
    kn = known.expand(b, n, c)
    if n < 3:
        return x
    zero = torch.zeros_like(x)

    def shift(a: torch.Tensor, s: int) -> torch.Tensor:  # a[t + s], zero-padded
        out = torch.zeros_like(a)
        if s > 0:
            out[:, :-s] = a[:, s:]
        else:
            out[:, -s:] = a[:, :s]
        return out

    def kshift(s: int) -> torch.Tensor:
        out = torch.zeros_like(k)
        if s > 0:
            out[:, :-s] = k[:, s:]
        else:
            out[:, -s:] = k[:, :s]
        return out

    tpos = torch.arange(n, device=x.device).view(1, n, 1)
    has_prev, has_next = tpos >= 1, tpos <= n - 2
    gen_prev, gen_next = ~kshift(-1) & has_prev, ~kshift(1) & has_next
    # a kept frame k whose previous frame is generated: the generated run before it
    v_known = torch.where(kshift(1) & has_next, shift(kn, 1) - kn, zero)
    v_gen = torch.where(~kshift(-2) & (tpos >= 2), shift(x, -1) - shift(x, -2), v_known)
    before = torch.where(k & gen_prev, kn - 0.5 * (v_known + v_gen) - shift(x, -1), zero)
    # a kept frame k whose next frame is generated: the generated run after it
    v_known = torch.where(kshift(-1) & has_prev, kn - shift(kn, -1), zero)
    v_gen = torch.where(~kshift(2) & (tpos <= n - 3), shift(x, 2) - shift(x, 1), v_known)
    after = torch.where(k & gen_next, kn + 0.5 * (v_known + v_gen) - shift(x, 1), zero)
    return x + border_fade(k, before, frames, offset_after=after)
