"""BVH export and import of SMPL motions.

The written file:

* the SMPL 24-joint tree (``justlmd.lmd_dataset.core.skeleton``: names, parents) with the mean-body rest
  offsets ``REST_OFFSETS``, in **centimetres by default** (the unit Maya, MotionBuilder, Unity
  and most BVH tools assume; pass ``units="m"`` for metres). Blender's importer takes the unit
  through its *Scale* option: 0.01 for a centimetre file, 1.0 for a metre file;
* y-up, right-handed, the dancer facing +z in the rest pose (BVH's usual frame; Blender's
  importer converts to its z-up with its default axis settings);
* the root ``pelvis`` with 6 channels ``Xposition Yposition Zposition Zrotation Xrotation Yrotation``,
  every other joint with ``Zrotation Xrotation Yrotation``: rotation order **ZXY**, intrinsic, in
  degrees, so the local rotation is ``R = Rz(z) @ Rx(x) @ Ry(y)`` (column vectors) - exactly the
  SMPL local rotation of that joint (the SMPL rest pose has identity rotations);
* the root position is the world position of the pelvis (``Motion.trans``), so forward kinematics
  ``p_j = p_parent + G_parent @ offset_j`` reproduces ``Motion.joints()``;
* ``End Site`` blocks on the five leaves (toes, head top, finger tips);
* ``Frame Time`` = 1 / fps.

Euler angles are made continuous over time (the equivalent solution and the 360-degree turn
nearest to the previous frame are chosen), so keyframe curves do not jump at +-180 degrees.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import torch

from justlmd.lmd_dataset.core.io_utils import atomic_path
from justlmd.lmd_dataset.core.rotations import (
    axis_angle_to_matrix,
    euler_to_matrix,
    matrix_to_axis_angle,
    matrix_to_euler,
)
from justlmd.lmd_dataset.core.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, REST_OFFSETS

from ._common import check_destination

if TYPE_CHECKING:
    from justlmd.lmd_dataset.core.motion import Motion

__all__ = ["BVH_ROTATION_ORDER", "END_SITES", "BvhFile", "BvhFormatError", "read_bvh", "write_bvh"]

BVH_ROTATION_ORDER = "ZXY"
_UNIT_SCALE = {"m": 1.0, "cm": 100.0}

# End-site offsets (metres, parent frame = the leaf joint): toe tips, top of the head, finger tips.
END_SITES: dict[int, tuple[float, float, float]] = {
    10: (0.0, -0.01, 0.06),
    11: (0.0, -0.01, 0.06),
    15: (0.0, 0.16, 0.02),
    22: (0.09, 0.0, 0.0),
    23: (-0.09, 0.0, 0.0),
}


class BvhFormatError(ValueError):
    """A malformed BVH file; the message names the file and line."""


def _children() -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in range(NUM_JOINTS)]
    for j, p in enumerate(PARENTS):
        if p >= 0:
            kids[p].append(j)
    return kids


def _dfs_order() -> list[int]:
    kids, order, stack = _children(), [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(kids[j]))
    return order


def _continuous_euler(angles: np.ndarray) -> np.ndarray:
    """Pick, per frame, the equivalent Euler triple nearest to the previous frame's (radians).

    angles: (T, J, 3) in the principal range (middle angle in [-pi/2, pi/2]). For any order,
    (a, b, c) and (a + pi, pi - b, c + pi) give the same matrix; each is further shifted by the
    multiple of 2 pi nearest to the previous frame.
    """
    out = angles.copy()
    alt = np.stack([angles[..., 0] + np.pi, np.pi - angles[..., 1], angles[..., 2] + np.pi], -1)
    two_pi = 2 * np.pi
    for t in range(1, angles.shape[0]):
        prev = out[t - 1]
        best = None
        best_cost = None
        for cand in (angles[t], alt[t]):
            shifted = cand + two_pi * np.round((prev - cand) / two_pi)
            cost = np.abs(shifted - prev).sum(-1)
            if best is None:
                best, best_cost = shifted, cost
            else:
                take = cost < best_cost - 1e-9
                best = np.where(take[:, None], shifted, best)
                best_cost = np.where(take, cost, best_cost)
        out[t] = best
    return out


def _fmt(x: float, digits: int) -> str:
    s = f"{x:.{digits}f}"
    # "-0.000000" reads as noise in diffs
    return "0" if float(s) == 0.0 else s.rstrip("0").rstrip(".")


def write_bvh(
    path: str | os.PathLike,
    motion: Motion,
    units: Literal["cm", "m"] = "cm",
    offsets: np.ndarray | None = None,
    continuous: bool = True,
) -> Path:
    """Write ``motion`` as a BVH file (see the module docstring for the conventions).

    Args:
        path: the ``.bvh`` to write (atomically).
        motion: T frames; ``poses`` (T, 72) axis-angle, ``trans`` (T, 3) pelvis world position (m).
        units: ``"cm"`` (default) or ``"m"`` for offsets and root positions.
        offsets: (24, 3) rest offsets in metres; defaults to ``skeleton.REST_OFFSETS``, the
            skeleton ``Motion.joints()`` uses.
        continuous: make Euler angles continuous over time (recommended for editing in DCC tools).

    Returns:
        The written path.
    """
    check_destination(path)
    if units not in _UNIT_SCALE:
        raise ValueError(f"units must be 'cm' or 'm', got {units!r}")
    scale = _UNIT_SCALE[units]
    off = np.asarray(REST_OFFSETS if offsets is None else offsets, dtype=np.float64)
    if off.shape != (NUM_JOINTS, 3):
        raise ValueError(f"offsets must be ({NUM_JOINTS}, 3), got {off.shape}")
    T = motion.num_frames
    poses = torch.as_tensor(np.asarray(motion.poses, dtype=np.float64).reshape(T, NUM_JOINTS, 3))
    euler = matrix_to_euler(axis_angle_to_matrix(poses), BVH_ROTATION_ORDER).numpy()
    if continuous and T > 1:
        euler = _continuous_euler(euler)
    deg = np.degrees(euler)  # (T, 24, 3) in channel order Z, X, Y
    root_pos = np.asarray(motion.trans, dtype=np.float64) * scale
    kids = _children()
    order = _dfs_order()
    rot_channels = " ".join(f"{a}rotation" for a in BVH_ROTATION_ORDER)

    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        ind = "  " * depth
        head = "ROOT" if j == 0 else "JOINT"
        lines.append(f"{ind}{head} {JOINT_NAMES[j]}")
        lines.append(f"{ind}{{")
        o = off[j] * scale if j else np.zeros(3)
        lines.append(f"{ind}  OFFSET {' '.join(_fmt(v, 6) for v in o)}")
        if j == 0:
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{ind}  CHANNELS 3 {rot_channels}")
        for c in kids[j]:
            emit(c, depth + 1)
        if not kids[j]:
            end = np.asarray(END_SITES.get(j, (0.0, 0.05, 0.0))) * scale
            lines.append(f"{ind}  End Site")
            lines.append(f"{ind}  {{")
            lines.append(f"{ind}    OFFSET {' '.join(_fmt(v, 6) for v in end)}")
            lines.append(f"{ind}  }}")
        lines.append(f"{ind}}}")

    emit(0, 0)
    lines.append("MOTION")
    lines.append(f"Frames: {T}")
    lines.append(f"Frame Time: {1.0 / float(motion.fps):.8f}")
    per_frame = np.concatenate([root_pos, deg[:, order].reshape(T, -1)], axis=1)
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in per_frame)
    text = "\n".join(lines) + "\n" + body + "\n"
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="ascii")
    return path


# --------------------------------------------------------------------------------------------
# reading


@dataclass
class BvhFile:
    """A parsed BVH file (any hierarchy), values as written in the file.

    Attributes:
        names: joint names in file (depth-first) order.
        parents: parent index per joint (-1 for the root), file order.
        offsets: (J, 3) rest offsets in file units.
        channels: per joint the channel names, e.g. ``["Zrotation", "Xrotation", "Yrotation"]``.
        end_sites: joint index -> end-site offset (3,), file units.
        frame_time: seconds per frame.
        values: (T, C) channel values per frame (positions in file units, angles in degrees).
        source: the path, for messages.
    """

    names: list[str]
    parents: list[int]
    offsets: np.ndarray
    channels: list[list[str]]
    end_sites: dict[int, np.ndarray]
    frame_time: float
    values: np.ndarray
    source: str = ""
    _columns: list[slice] = field(default_factory=list, repr=False)

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per frame local rotations (T, J, 3, 3) and translations (T, J, 3) (file units).

        A joint's translation is its offset, replaced by its position channels where it has them.
        """
        T, J = self.num_frames, len(self.names)
        rot = np.tile(np.eye(3), (T, J, 1, 1))
        pos = np.tile(self.offsets[None], (T, 1, 1)).astype(np.float64)
        for j, (chans, cols) in enumerate(zip(self.channels, self._columns)):
            vals = self.values[:, cols]
            rot_axes = ""
            rot_vals = []
            for c, name in enumerate(chans):
                axis, kind = name[0].upper(), name[1:].lower()
                if kind == "position":
                    pos[:, j, "XYZ".index(axis)] = vals[:, c]
                else:
                    rot_axes += axis
                    rot_vals.append(vals[:, c])
            if rot_axes:
                if len(rot_axes) != 3:
                    # Rare partial rotation channel sets: compose the present axes one by one.
                    m = np.tile(np.eye(3), (T, 1, 1))
                    for axis, v in zip(rot_axes, rot_vals):
                        m = m @ _axis_rotation(axis, np.radians(v))
                    rot[:, j] = m
                else:
                    ang = torch.as_tensor(np.radians(np.stack(rot_vals, -1)))
                    rot[:, j] = euler_to_matrix(ang, rot_axes).numpy()
        return rot, pos

    def joint_positions(self) -> np.ndarray:
        """World joint positions (T, J, 3) in file units by forward kinematics."""
        rot, pos = self.local_transforms()
        T, J = rot.shape[:2]
        glob = np.zeros_like(rot)
        world = np.zeros((T, J, 3))
        for j, p in enumerate(self.parents):
            if p < 0:
                glob[:, j] = rot[:, j]
                world[:, j] = pos[:, j]
            else:
                glob[:, j] = glob[:, p] @ rot[:, j]
                world[:, j] = world[:, p] + np.einsum("tab,tb->ta", glob[:, p], pos[:, j])
        return world

    def unit_scale(self) -> float:
        """File units per metre, guessed from the skeleton size (100 for cm, 1 for m).

        A human skeleton's bones sum to a few metres; in centimetres they sum to hundreds.
        """
        total = float(np.linalg.norm(self.offsets, axis=1).sum())
        return 100.0 if total > 30.0 else 1.0

    def to_motion(self, units: Literal["auto", "cm", "m"] = "auto") -> Motion:
        """Convert a file with the SMPL 24-joint hierarchy (names as ``skeleton.JOINT_NAMES``) to a
        ``Motion``. Joint order in the file may differ; it is mapped by name."""
        from justlmd.lmd_dataset.core.motion import Motion

        missing = [n for n in JOINT_NAMES if n not in self.names]
        if missing:
            raise BvhFormatError(f"{self.source}: not a SMPL 24-joint skeleton; missing joints {missing}")
        idx = [self.names.index(n) for n in JOINT_NAMES]
        for j, fi in enumerate(idx):
            want = JOINT_NAMES[PARENTS[j]] if PARENTS[j] >= 0 else None
            have = self.names[self.parents[fi]] if self.parents[fi] >= 0 else None
            if want != have:
                raise BvhFormatError(
                    f"{self.source}: joint {JOINT_NAMES[j]!r} has parent {have!r}, expected {want!r}"
                )
        scale = self.unit_scale() if units == "auto" else _UNIT_SCALE[units]
        rot, pos = self.local_transforms()
        offsets_m = self.offsets[idx] / scale
        offsets_m[0] = 0.0
        err = float(np.abs(offsets_m - REST_OFFSETS).max())
        if err > 1e-3:
            warnings.warn(
                f"{self.source}: rest offsets differ from the SMPL mean body by up to {err * 100:.1f} cm; "
                "the Motion uses the mean body, so its joints will not match this file's exactly",
                stacklevel=2,
            )
        local = torch.as_tensor(rot[:, idx])
        poses = matrix_to_axis_angle(local).numpy().reshape(self.num_frames, NUM_JOINTS * 3)
        root = pos[:, idx[0]] / scale
        return Motion(poses=poses, trans=root, fps=self.fps)


def _axis_rotation(axis: str, a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    m[..., i, i] = 1
    m[..., j, j], m[..., j, k], m[..., k, j], m[..., k, k] = c, -s, s, c
    return m


_VALID_CHANNELS = {f"{a}{k}" for a in "XYZ" for k in ("position", "rotation")}


def read_bvh(path: str | os.PathLike) -> BvhFile:
    """Parse a BVH file (hierarchy + motion). Errors name the file and line.

    Use ``.joint_positions()`` for forward kinematics in file units, ``.to_motion()`` for a SMPL
    ``Motion``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"BVH file not found: {path}")
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.splitlines()
    src = str(path)
    hierarchy = _Hierarchy(lines, src)
    frame_time, values = _read_motion(lines, hierarchy.motion_line, hierarchy.channels, src)
    cols, c0 = [], 0
    for c in hierarchy.channels:
        cols.append(slice(c0, c0 + len(c)))
        c0 += len(c)
    return BvhFile(
        names=hierarchy.names,
        parents=hierarchy.parents,
        offsets=np.array(hierarchy.offsets, dtype=np.float64),
        channels=hierarchy.channels,
        end_sites=hierarchy.end_sites,
        frame_time=frame_time,
        values=values,
        source=src,
        _columns=cols,
    )


class _Hierarchy:
    """The HIERARCHY section parsed: joint names, parents, offsets, channels and end sites, and
    the line number of ``MOTION``. Errors name the file and line."""

    def __init__(self, lines: list[str], src: str):
        self.src = src
        # tokens with their line numbers; braces may stick to words in hand-edited files
        self.toks: list[tuple[str, int]] = []
        self.motion_line = None
        for n, line in enumerate(lines, 1):
            if line.strip().upper() == "MOTION":
                self.motion_line = n
                break
            for t in re.findall(r"[{}]|[^\s{}]+", line):
                self.toks.append((t, n))
        if self.motion_line is None:
            raise BvhFormatError(f"{src}: no MOTION section")
        self.pos = 0
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float]] = []
        self.channels: list[list[str]] = []
        self.end_sites: dict[int, np.ndarray] = {}
        self.take("HIERARCHY")
        self.take("ROOT")
        self.joint(-1)
        if self.pos != len(self.toks):
            t, n = self.toks[self.pos]
            raise BvhFormatError(f"{src}:{n}: unexpected {t!r} after the root joint")

    def take(self, expect: str | None = None) -> tuple[str, int]:
        if self.pos >= len(self.toks):
            raise BvhFormatError(f"{self.src}: unexpected end of HIERARCHY (before line {self.motion_line})")
        t, n = self.toks[self.pos]
        self.pos += 1
        if expect is not None and t.upper() != expect.upper():
            raise BvhFormatError(f"{self.src}:{n}: expected {expect!r}, got {t!r}")
        return t, n

    def number(self) -> float:
        t, n = self.take()
        try:
            return float(t)
        except ValueError:
            raise BvhFormatError(f"{self.src}:{n}: expected a number, got {t!r}") from None

    def joint(self, parent: int) -> None:
        name, n = self.take()
        me = len(self.names)
        self.names.append(name)
        self.parents.append(parent)
        self.take("{")
        self.take("OFFSET")
        self.offsets.append([self.number(), self.number(), self.number()])
        t, n = self.take("CHANNELS")
        k = int(self.number())
        chans = [self.take()[0] for _ in range(k)]
        norm = [c[:1].upper() + c[1:].lower() for c in chans]  # "XROTATION" / "xrotation" -> "Xrotation"
        for c, nc in zip(chans, norm):
            if nc not in _VALID_CHANNELS:
                raise BvhFormatError(f"{self.src}:{n}: unknown channel {c!r} for joint {name!r}")
        self.channels.append(norm)
        while True:
            t, n = self.take()
            u = t.upper()
            if u == "JOINT":
                self.joint(me)
            elif u == "END":
                self.take("Site")
                self.take("{")
                self.take("OFFSET")
                self.end_sites[me] = np.array([self.number(), self.number(), self.number()])
                self.take("}")
            elif t == "}":
                return
            else:
                raise BvhFormatError(
                    f"{self.src}:{n}: expected JOINT, End Site or '}}' in joint {name!r}, got {t!r}"
                )


def _read_motion(
    lines: list[str], motion_line: int, channels: list[list[str]], src: str
) -> tuple[float, np.ndarray]:
    """The MOTION section: ``(frame time in seconds, values (frames, channels))``."""
    rest = lines[motion_line:]

    def header(i: int, key: str) -> str:
        if i >= len(rest) or not rest[i].strip().lower().startswith(key.lower()):
            raise BvhFormatError(f"{src}:{motion_line + i + 1}: expected '{key} ...'")
        return rest[i].split(":", 1)[1].strip()

    try:
        num_frames = int(header(0, "Frames:"))
        frame_time = float(header(1, "Frame Time:"))
    except ValueError as exc:
        raise BvhFormatError(f"{src}: bad Frames / Frame Time header ({exc})") from None
    if frame_time <= 0 or not math.isfinite(frame_time):
        raise BvhFormatError(f"{src}:{motion_line + 2}: Frame Time must be positive, got {frame_time}")
    n_chan = sum(len(c) for c in channels)
    data_lines = [(i, ln) for i, ln in enumerate(rest[2:], motion_line + 3) if ln.strip()]
    if len(data_lines) < num_frames:
        raise BvhFormatError(f"{src}: header says {num_frames} frames but the file has {len(data_lines)}")
    values = np.empty((num_frames, n_chan))
    for f, (ln_no, ln) in enumerate(data_lines[:num_frames]):
        parts = ln.split()
        if len(parts) != n_chan:
            raise BvhFormatError(f"{src}:{ln_no}: frame {f} has {len(parts)} values, expected {n_chan}")
        try:
            values[f] = [float(p) for p in parts]
        except ValueError:
            raise BvhFormatError(f"{src}:{ln_no}: frame {f} has a value that is not a number") from None
    if not np.isfinite(values).all():
        bad = int(np.argmax(~np.isfinite(values).all(1)))
        raise BvhFormatError(f"{src}: frame {bad} has a non-finite value")
    return frame_time, values
