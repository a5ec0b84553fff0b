"""Read AIST++ dance motion (real professional dancers) into canonical :class:`Motion` pieces.

AIST++ (Li et al., ICCV 2021, CC BY 4.0, built on the AIST Dance Video Database of Tsuchida et
al., ISMIR 2019) gives SMPL fits of 30 dancers in ten street-dance genres. The folder read here
holds one ``motions/NAME.npz`` per sequence with ``poses`` (T, 72) axis-angle, ``trans`` (T, 3)
metres, ``fps`` (30), ``genre``, ``music``, ``bpm``, ``dancer``, ``situation`` (``BM`` basic,
``FM`` freestyle); the full release's ``motions/*.pkl`` are not read (no pickle loading).

What :func:`load_aistpp` does to each sequence, in order:

1. **Glitch repair or cut.** The multi-view fits contain fitting glitches: a joint that moves
   more than :data:`MAX_JOINT_STEP` (0.6 m) in one frame at 30 fps (real hands stay below
   0.46 m at the 99.9th percentile), or a root that turns more than :data:`MAX_ROOT_TURN_DEG`
   (60 deg) in one frame (real spins stay below about 25 deg a frame). A glitch that leaves and
   comes back within :data:`MAX_REPAIR_FRAMES` frames is repaired: its frames are replaced by
   the slerp (rotations) / lerp (translation) between the clean frames either side. Any other
   glitch cuts the sequence there; pieces shorter than ``min_seconds`` are dropped.
2. **Floor.** Each piece is levelled, grounded at y = 0 and centred in x/z exactly as the
   EasyMocap conversion does (:func:`justlmd.lmd_dataset.core.easymocap.canonicalize`): AIST++'s floor
   sits at y = 0.84-1.06 m.
3. **Beat phase.** AIST++ ships no music here, only each dance's tempo. The phase of the beat
   grid is estimated from the motion (:func:`estimate_beat_phase`): the kinematic beats (minima of
   the smoothed mean joint speed, :func:`justlmd.lmd_dataset.core.metrics.motion_beat_frames`) folded
   modulo the beat period; their circular mean is the phase, their phase-locking value how sharp
   it is. Its accuracy is measured by split-half agreement (:func:`beat_phase_agreement`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.motion import Motion
from ..core.pops import interpolate_frames, rotvec_quats

FPS = 30
MAX_JOINT_STEP = 0.6  # metres a joint may move in one frame at 30 fps before it counts as a glitch
MAX_ROOT_TURN_DEG = 60.0  # degrees the root may turn in one frame before it counts as a glitch
MAX_REPAIR_FRAMES = 8  # a glitch that returns within this many frames is interpolated over
GENRES = {
    "BR": "break", "PO": "pop", "LO": "lock", "MH": "middle hip-hop", "LH": "LA-style hip-hop",
    "HO": "house", "WA": "waack", "KR": "krump", "JS": "street jazz", "JB": "ballet jazz",
}  # fmt: skip
REQUIRED_KEYS = ("poses", "trans", "bpm", "genre", "dancer")
# Dancers kept out of every training set in this project (one of the two dancers of four
# genres), so that "how human" is measured on people the model never saw.
HELD_OUT_DANCERS = ("d02", "d05", "d11", "d23")
CREDIT = (
    'AIST++ Dance Motion Dataset (R. Li, S. Yang, D. A. Ross, A. Kanazawa, "AI Choreographer: Music '
    'Conditioned 3D Dance Generation with AIST++", ICCV 2021; CC BY 4.0, Google LLC), built on the AIST '
    "Dance Video Database (S. Tsuchida, S. Fukayama, M. Hamasaki, M. Goto, ISMIR 2019)"
)


class AistppFormatError(ValueError):
    """An AIST++ file that is not what :mod:`justlmd.lmd_dataset.ingest.aistpp` reads; names the file."""


@dataclass
class AistPiece:
    """One clean, canonical piece of an AIST++ sequence.

    Attributes:
        name: ``<sequence>`` or ``<sequence>#<k>`` for the k-th piece of a cut sequence.
        sequence: the AIST++ sequence name; ``first_frame``: this piece's first frame in it.
        motion: canonical :class:`Motion` (30 fps, y-up, metres, ground at y = 0, x/z centred).
        genre, dancer, music, situation: from the file; ``bpm``: the music's tempo.
        beat_phase: seconds from the piece's frame 0 to its first estimated beat, in
            ``[0, 60 / bpm)``; ``beat_plv``: the phase-locking value of its kinematic beats at
            that tempo (0 = no sign of the beat, 1 = every kinematic beat at one phase).
        repaired_frames: frames replaced by interpolation over a glitch.
    """

    name: str
    sequence: str
    first_frame: int
    motion: Motion
    genre: str
    dancer: str
    music: str
    situation: str
    bpm: float
    beat_phase: float
    beat_plv: float
    repaired_frames: int = 0

    @property
    def seconds_per_beat(self) -> float:
        return 60.0 / self.bpm

    def beat_times(self) -> np.ndarray:
        """Estimated beat times (seconds from frame 0) over the piece."""
        n = int(math.floor((self.motion.duration - self.beat_phase) / self.seconds_per_beat)) + 1
        return self.beat_phase + np.arange(max(n, 0)) * self.seconds_per_beat


@dataclass
class GlitchReport:
    """How much of a folder the glitch handling changed."""

    sequences: int = 0
    frames: int = 0
    glitch_events: int = 0
    repaired_events: int = 0
    repaired_frames: int = 0
    cut_events: int = 0
    dropped_frames: int = 0
    sequences_touched: int = 0
    root_turn_over_30: int = 0  # sequences with a frame-to-frame root turn above 30 deg (before)
    root_turn_over_30_after: int = 0
    max_joint_step_before: float = 0.0
    max_joint_step_after: float = 0.0
    max_root_turn_before: float = 0.0
    max_root_turn_after: float = 0.0
    per_sequence: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "per_sequence"}
        d["dropped_share"] = self.dropped_frames / max(self.frames, 1)
        d["repaired_share"] = self.repaired_frames / max(self.frames, 1)
        return d


def _check(path: Path, z) -> None:
    missing = [k for k in REQUIRED_KEYS if k not in z]
    if missing:
        raise AistppFormatError(f"{path}: missing the field(s) {missing}; expected {list(REQUIRED_KEYS)}")
    poses, trans = z["poses"], z["trans"]
    if poses.ndim != 2 or poses.shape[1] != 72:
        raise AistppFormatError(f"{path}: 'poses' must be (T, 72) SMPL axis-angle, got {poses.shape}")
    if trans.shape != (poses.shape[0], 3):
        raise AistppFormatError(f"{path}: 'trans' must be (T, 3) metres matching 'poses', got {trans.shape}")
    if not (np.isfinite(poses).all() and np.isfinite(trans).all()):
        raise AistppFormatError(f"{path}: 'poses' / 'trans' contain NaN or inf")
    fps = float(z["fps"]) if "fps" in z else float(FPS)
    if abs(fps - FPS) > 1e-6:
        raise AistppFormatError(f"{path}: fps {fps:g}; this reader expects the {FPS} fps files")
    bpm = float(z["bpm"])
    if not 40.0 <= bpm <= 240.0:
        raise AistppFormatError(f"{path}: 'bpm' {bpm:g} is not a dance tempo (40-240)")


def read_npz(path: str | os.PathLike) -> dict:
    """One AIST++ ``.npz`` as plain values (poses float64 (T, 72), trans (T, 3), meta strings).

    Raises:
        AistppFormatError: naming the file and the field for a missing or malformed field.
        FileNotFoundError: no such file.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"AIST++ motion file not found: {p}")
    try:
        z = np.load(p, allow_pickle=False)
    except Exception as exc:  # numpy raises several types for a corrupt archive
        raise AistppFormatError(f"{p}: not a readable .npz ({exc})") from exc
    with z:
        _check(p, z)
        return {
            "name": p.stem,
            "poses": z["poses"].astype(np.float64),
            "trans": z["trans"].astype(np.float64),
            "bpm": float(z["bpm"]),
            "genre": str(z["genre"]),
            "dancer": str(z["dancer"]),
            "music": str(z["music"]) if "music" in z else "",
            "situation": str(z["situation"]) if "situation" in z else "",
        }


def frame_steps(poses: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame transition ``t -> t+1`` (T-1,): the largest joint displacement (metres) and the
    root's turn (degrees)."""
    from ..core.kinematics import smpl_to_joints
    from ..core.metrics import root_turn_per_frame

    j = smpl_to_joints(poses, trans)
    step = np.linalg.norm(np.diff(j, axis=0), axis=-1).max(axis=1) if len(j) > 1 else np.zeros(0)
    return step, root_turn_per_frame(poses)


def repair_glitches(
    poses: np.ndarray, trans: np.ndarray, max_step: float = MAX_JOINT_STEP,
    max_turn_deg: float = MAX_ROOT_TURN_DEG, max_repair: int = MAX_REPAIR_FRAMES,
) -> tuple[np.ndarray, np.ndarray, list[int], dict]:  # fmt: skip
    """Repair short glitches and find the cuts for the rest.

    Returns ``(poses, trans, cuts, info)``: copies with the repaired frames interpolated, the
    sorted transitions ``t`` (between frames t and t+1) at which the sequence must be cut, and
    ``info`` = ``{"events", "repaired_events", "repaired_frames"}``. A repair replaces the frames
    between two glitch transitions ``a < b`` (``b - a <= max_repair``) when the straight path
    from frame ``a`` to frame ``b + 1`` is itself within the limits.
    """
    poses, trans = poses.copy(), trans.copy()
    step, turn = frame_steps(poses, trans)
    bad = np.nonzero((step > max_step) | (turn > max_turn_deg))[0]
    info = {"events": int(len(bad)), "repaired_events": 0, "repaired_frames": 0}
    if len(bad) == 0:
        return poses, trans, [], info
    from ..core.kinematics import smpl_to_joints

    joints = smpl_to_joints(poses, trans)
    cuts: list[int] = []
    i = 0
    while i < len(bad):
        a = int(bad[i])
        # the furthest later glitch transition within reach that closes the excursion
        done = False
        for k in range(len(bad) - 1, i, -1):
            b = int(bad[k])
            if b - a > max_repair:
                continue
            span = b + 1 - a
            per_frame = np.linalg.norm(joints[b + 1] - joints[a], axis=-1).max() / span
            qa, qb = rotvec_quats(poses[a : a + 1, :3])[0, 0], rotvec_quats(poses[b + 1 : b + 2, :3])[0, 0]
            ang = math.degrees(2.0 * math.acos(min(1.0, abs(float((qa * qb).sum())))))
            if per_frame <= max_step and ang / span <= max_turn_deg:
                trial_p, trial_t = poses[a : b + 2].copy(), trans[a : b + 2].copy()
                interpolate_frames(trial_p, trial_t, 0, span)
                st, tu = frame_steps(trial_p, trial_t)
                if st.max() > max_step or tu.max() > max_turn_deg:
                    continue  # the interpolated path itself is too fast (an arc, not a line)
                poses[a : b + 2], trans[a : b + 2] = trial_p, trial_t
                info["repaired_events"] += k - i + 1
                info["repaired_frames"] += b - a
                i = k + 1
                done = True
                break
        if not done:
            cuts.append(a)
            i += 1
    return poses, trans, sorted(set(cuts)), info


def estimate_beat_phase(joints: np.ndarray, bpm: float, fps: float = FPS) -> tuple[float, float]:
    """Beat phase of a dance at a known tempo: ``(phase seconds in [0, 60/bpm), PLV)``.

    The kinematic beats (:func:`justlmd.lmd_dataset.core.metrics.motion_beat_frames`) are folded modulo
    the beat period; the phase is their circular mean, the PLV the length of that mean (NaN phase
    -> 0.0 and PLV 0 with fewer than 4 kinematic beats)."""
    from ..core.metrics import motion_beat_frames

    period = 60.0 / float(bpm)
    mb = motion_beat_frames(joints).astype(np.float64) / fps
    if len(mb) < 4:
        return 0.0, 0.0
    z = np.exp(2j * np.pi * mb / period).mean()
    phase = (np.angle(z) / (2 * np.pi)) % 1.0
    return float(phase * period), float(abs(z))


def beat_phase_agreement(joints: np.ndarray, bpm: float, fps: float = FPS) -> float | None:
    """Split-half check of :func:`estimate_beat_phase`: the circular difference (seconds, >= 0)
    between the phases estimated on the first and second half of the dance (None when a half
    has too few kinematic beats)."""
    n = len(joints)
    if n < 8 * fps:
        return None
    h = n // 2
    p1, r1 = estimate_beat_phase(joints[:h], bpm, fps)
    p2, r2 = estimate_beat_phase(joints[h:], bpm, fps)
    if r1 == 0.0 or r2 == 0.0:
        return None
    period = 60.0 / bpm
    p2 = (p2 + h / fps) % period  # the second half's phase on the first half's clock
    d = abs(p1 - p2) % period
    return float(min(d, period - d))


def sequence_files(root: str | os.PathLike) -> list[Path]:
    """The ``.npz`` files of an AIST++ folder (``root/motions/*.npz`` or ``root/*.npz``), sorted.

    Raises FileNotFoundError (no folder) or ValueError (no ``.npz`` in it)."""
    r = Path(root)
    if not r.is_dir():
        raise FileNotFoundError(f"AIST++ folder not found: {r}")
    base = r / "motions" if (r / "motions").is_dir() else r
    files = sorted(base.glob("*.npz"))
    if not files:
        raise ValueError(f"{r}: no AIST++ .npz motion files (expected {base}/NAME.npz)")
    return files


def load_sequence(
    path: str | os.PathLike, min_seconds: float = 2.0, report: GlitchReport | None = None
) -> list[AistPiece]:
    """One AIST++ file -> its clean canonical pieces (see the module docstring)."""
    from ..core.easymocap import canonicalize

    raw = read_npz(path)
    poses, trans = raw["poses"], raw["trans"]
    step0, turn0 = frame_steps(poses, trans)
    poses, trans, cuts, info = repair_glitches(poses, trans)
    bounds = [0, *[c + 1 for c in cuts], len(poses)]
    pieces: list[AistPiece] = []
    min_frames = int(round(min_seconds * FPS))
    dropped = 0
    for k, (s, e) in enumerate(zip(bounds[:-1], bounds[1:])):
        if e - s < max(min_frames, 2):
            dropped += e - s
            continue
        p, t, _ = canonicalize(poses[s:e], trans[s:e], FPS)
        motion = Motion(poses=p, trans=t, fps=FPS)
        phase, plv = estimate_beat_phase(motion.joints(), raw["bpm"])
        name = raw["name"] if len(bounds) == 2 else f"{raw['name']}#{k}"
        rep = int(info["repaired_frames"]) if k == 0 else 0  # counted once per sequence
        pieces.append(
            AistPiece(
                name,
                raw["name"],
                s,
                motion,
                raw["genre"],
                raw["dancer"],
                raw["music"],
                raw["situation"],
                raw["bpm"],
                phase,
                plv,
                rep,
            )  # fmt: skip
        )
    if report is not None:
        report.sequences += 1
        report.frames += len(poses)
        report.glitch_events += info["events"]
        report.repaired_events += info["repaired_events"]
        report.repaired_frames += info["repaired_frames"]
        report.cut_events += len(cuts)
        report.dropped_frames += dropped
        report.sequences_touched += int(info["events"] > 0)
        report.root_turn_over_30 += int(turn0.size > 0 and turn0.max() > 30.0)
        if turn0.size:
            report.max_joint_step_before = max(report.max_joint_step_before, float(step0.max()))
            report.max_root_turn_before = max(report.max_root_turn_before, float(turn0.max()))
        after_turn = 0.0
        for pc in pieces:
            st, tu = frame_steps(pc.motion.poses.astype(np.float64), pc.motion.trans.astype(np.float64))
            if st.size:
                report.max_joint_step_after = max(report.max_joint_step_after, float(st.max()))
                report.max_root_turn_after = max(report.max_root_turn_after, float(tu.max()))
                after_turn = max(after_turn, float(tu.max()))
        report.root_turn_over_30_after += int(after_turn > 30.0)
        if info["events"]:
            report.per_sequence[raw["name"]] = {**info, "cuts": len(cuts), "dropped_frames": dropped}
    return pieces


def load_aistpp(
    root: str | os.PathLike,
    dancers: Iterable[str] | None = None,
    exclude_dancers: Iterable[str] | None = None,
    genres: Iterable[str] | None = None,
    min_seconds: float = 2.0,
    progress: bool = False,
) -> tuple[list[AistPiece], GlitchReport]:
    """Read an AIST++ folder into clean canonical pieces, with a report of the glitch handling.

    Args:
        root: the folder (``motions/*.npz`` inside, or the files themselves).
        dancers / exclude_dancers / genres: keep only these dancers (``d01`` ...), drop those,
            keep only these genre codes (``BR`` ...).
        min_seconds: pieces shorter than this after cutting are dropped.
    """
    from tqdm.auto import tqdm

    keep = set(dancers) if dancers is not None else None
    drop = set(exclude_dancers or ())
    want_genres = set(genres) if genres is not None else None
    report = GlitchReport()
    pieces: list[AistPiece] = []
    for f in tqdm(sequence_files(root), desc="AIST++", unit="seq", disable=not progress):
        parts = f.stem.split("_")
        dancer = next((p for p in parts if p.startswith("d") and p[1:].isdigit()), None)
        genre = parts[0][1:] if parts and parts[0].startswith("g") else None
        if dancer is not None and ((keep is not None and dancer not in keep) or dancer in drop):
            continue
        if genre is not None and want_genres is not None and genre not in want_genres:
            continue
        for pc in load_sequence(f, min_seconds, report):
            if (
                (keep is None or pc.dancer in keep)
                and pc.dancer not in drop
                and (want_genres is None or pc.genre in want_genres)
            ):
                pieces.append(pc)
    return pieces, report


__all__ = [
    "CREDIT", "GENRES", "HELD_OUT_DANCERS", "MAX_JOINT_STEP", "MAX_REPAIR_FRAMES", "MAX_ROOT_TURN_DEG",
    "AistPiece", "AistppFormatError", "GlitchReport", "beat_phase_agreement", "estimate_beat_phase",
    "frame_steps", "load_aistpp", "load_sequence", "read_npz", "repair_glitches",
    "sequence_files",
]  # fmt: skip
