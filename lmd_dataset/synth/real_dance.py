"""LMD-Synth 3's dancer: real AIST++ dancers warped onto a song's beat grid, with lyric gestures.

:func:`choreograph_real` returns the same :class:`~justlmd.lmd_dataset.synth.dance.DanceResult` as
the procedural dancer (:func:`~justlmd.lmd_dataset.synth.dance.choreograph`), so everything after it
(files, ground truth, gesture check) is shared. Per song:

1. **Genre and pieces by tempo.** One genre per song. A piece of real dance (an AIST++ sequence, or
   a clean part of one: :mod:`justlmd.lmd_dataset.ingest.aistpp`) fits a song of tempo ``T`` when one
   dancer beat can span ``m`` song beats (``m`` = 1, 2 for half time on fast songs, 1/2 for double
   time on slow ones) with the dance played at most :data:`MAX_STRETCH` (15 %) faster or slower.
   The genre is drawn among those with at least :data:`MIN_GENRE_SECONDS` of fitting dance.
2. **Phrases.** The song's beats are cut into phrases of :data:`PHRASE_BEATS` beats starting on a
   downbeat. A phrase goes on with the piece the last one danced when that piece has enough beats
   left (with probability :data:`CONTINUE_PROB`); otherwise it starts a new piece at one of its
   beats, chosen among :data:`CANDIDATES` random candidates as the one whose body pose and
   velocity at the join are closest to the dance so far (a motion-graph transition).
3. **Time warp.** Each output frame's song beat position (fractional, so tempo changes in a real
   recording's grid are followed) is mapped to the dancer's beat position and so to a time in the
   piece: the dancer's estimated beats land exactly on the song's beats, and time between beats is
   warped linearly. Rotations are resampled on the sphere (quaternion slerp between the two
   nearest frames), the root linearly; the root's travel per beat is kept, so its speed is
   rescaled with the tempo.
4. **Joins.** A new piece is turned about the vertical and moved so that, at the join, its root
   heading and floor position are those of the dance so far, then cross-faded in over
   :data:`BLEND_FRAMES` frames either side of the downbeat (slerp of every joint's local
   rotation, smoothstep weights).
5. **Lyric gestures.** The procedural dancer is run on the same plan and lines for its gesture
   tracks only; on every keyword line its pose is composited onto the real dance with a
   smoothstep weight that rises over :data:`GESTURE_EASE_S` before the line and falls over as long
   after it, on sign-continuous quaternion tracks (no pops): every joint's local rotation, the
   root heading relative to the line's start, its travel and height. The whole body, also for arm
   gestures: the detectors count a line only when the called-for gesture and no other is present,
   and real dancers' kicks, squats and spins read as "step", "drop" and "turn" (measured on 95
   keyword lines of 10 songs: 64 % with only the upper body composited for arm gestures, 100 % with the whole
   body). The 17 keywords and their detectors are unchanged
   (:mod:`justlmd.lmd_dataset.core.gestures`).
6. **No pops.** Any joint that still moves more than :data:`justlmd.lmd_dataset.core.pops.POP_LIMIT_M` in one frame (the
   procedural gesture tracks jump at some line changes) has the jump spread over 9 frames.
7. **Feet.** Foot contacts are read again from the finished dance (speed below 0.3 m/s,
   :func:`justlmd.lmd_dataset.core.motion.foot_contacts`) and locked with the two-bone IK of
   :func:`justlmd.lmd_dataset.core.foot_lock.foot_lock`, so warping and blending leave no sliding foot.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.pops import smooth_pops
from ..ingest.aistpp import AistPiece
from .dance import BODY_GESTURES, UPPER_JOINTS, DanceResult
from .lyrics import SynthLine
from .music import BEATS_PER_BAR, SongPlan

FPS = 30
MAX_STRETCH = 0.15  # the dance may be played at most 15 % faster or slower than it was danced
MIN_GENRE_SECONDS = 60.0  # a genre must have this much fitting dance to be drawn for a song
PHRASE_BEATS = 8  # two bars
CONTINUE_PROB = 0.75
CANDIDATES = 16
BLEND_FRAMES = 8  # frames either side of a join over which a new piece is cross-faded in
GESTURE_EASE_S = 0.45  # seconds over which a gesture's weight rises before a line / falls after
EDGE_SKIP_S = 1.0  # seconds at each end of a piece not used (dancers stand still there)
_MULTIPLES = (1.0, 2.0, 0.5)  # song beats per dancer beat, in order of preference


# ---------------------------------------------------------------------------- quaternion helpers
def _aa_to_quat(aa: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    shape = aa.shape[:-1]
    q = Rotation.from_rotvec(aa.reshape(-1, 3)).as_quat()  # (x, y, z, w)
    return q.reshape(*shape, 4)


def _quat_to_aa(q: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    shape = q.shape[:-1]
    return Rotation.from_quat(q.reshape(-1, 4)).as_rotvec().reshape(*shape, 3)


def _slerp(q0: np.ndarray, q1: np.ndarray, w: np.ndarray, shortest: bool = True) -> np.ndarray:
    """Slerp of (..., 4) quaternions (along the shorter arc unless ``shortest`` is False: then
    from ``q0`` toward ``q1`` as signed); ``w`` broadcasts against (...)."""
    dot = (q0 * q1).sum(-1, keepdims=True)
    if shortest:
        q1 = np.where(dot < 0, -q1, q1)
        dot = np.abs(dot)
    dot = dot.clip(-1.0, 1.0)
    omega = np.arccos(dot)
    so = np.sin(omega)
    w = np.asarray(w, dtype=np.float64)[..., None]
    near = so < 1e-6
    safe = np.where(near, 1.0, so)
    a = np.where(near, 1.0 - w, np.sin((1.0 - w) * omega) / safe)
    b = np.where(near, w, np.sin(w * omega) / safe)
    q = a * q0 + b * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _continuous(q: np.ndarray) -> np.ndarray:
    """A (N, ..., 4) quaternion track with signs chosen so that consecutive frames agree."""
    if len(q) < 2:
        return q.copy()
    d = (q[1:] * q[:-1]).sum(-1)
    s = np.concatenate([np.ones((1, *d.shape[1:])), np.cumprod(np.where(d < 0, -1.0, 1.0), axis=0)], 0)
    return q * s[..., None]


def _blend_track(q0: np.ndarray, q1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Slerp of two (N, J, 4) quaternion tracks with weights ``w`` (N,), continuous in time.

    Per-frame shortest-arc slerp jumps when the two tracks' relative rotation passes 180 deg (the
    shorter arc switches sides): a pop. Here both tracks are made sign-continuous and, over each
    run of frames with ``w > 0``, one side is kept (the one most of the run's weight prefers), so
    the blend is continuous wherever ``w`` is."""
    q0, q1 = _continuous(q0), _continuous(q1)
    dot = (q0 * q1).sum(-1)  # (N, J)
    on = w > 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        sgn = np.where((dot[a:b] * w[a:b, None]).sum(0) < 0, -1.0, 1.0)
        q1[a:b] *= sgn[None, :, None]
    return _slerp(q0, q1, w[:, None], shortest=False)


def _blend_root(q0: np.ndarray, q1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Blend of two (N, 4) root-orientation tracks, continuous in time: the heading as an
    unwrapped angle (the difference starts within +-180 deg and then follows both tracks, so a
    spin of either dancer never flips the blend), the rest (tilt) by shortest-arc slerp."""
    h0, h1 = _heading(q0), _heading(q1)
    tilt0 = _qmul(_yaw_quat(-h0), q0)
    tilt1 = _qmul(_yaw_quat(-h1), q1)
    raw = np.unwrap(h1) - np.unwrap(h0)

    def anchored(i: int) -> np.ndarray:  # the branch of the difference that is within 180 deg at frame i
        return raw - raw[i] + (raw[i] + np.pi) % (2 * np.pi) - np.pi

    d = anchored(0)
    full = np.flatnonzero(w >= 1.0 - 1e-9)
    if full.size:
        # Fading out, anchor the difference at the end: a dancer who kept spinning during the
        # line (a real pirouette: 4.6 turns in 4 s was seen) is rejoined the short way, not by
        # unwinding every turn. At w = 1 either branch gives the same rotation.
        d[full[-1] :] = anchored(len(w) - 1)[full[-1] :]
    return _qmul(_yaw_quat(h0 + w * d), _slerp(tilt0, tilt1, w))


def _yaw_quat(angle: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotations by ``angle`` radians about +y."""
    a = np.asarray(angle, dtype=np.float64)
    return np.stack([np.zeros_like(a), np.sin(a / 2), np.zeros_like(a), np.cos(a / 2)], -1)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (x, y, z, w) quaternions: the rotation ``a`` after ``b``."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
         aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], -1,
    )  # fmt: skip


def _heading(q_root: np.ndarray) -> np.ndarray:
    """Yaw (radians) of the body's forward axis (+z of the root) for (..., 4) root quaternions."""
    from scipy.spatial.transform import Rotation

    shape = q_root.shape[:-1]
    fwd = Rotation.from_quat(q_root.reshape(-1, 4)).apply(np.array([0.0, 0.0, 1.0]))
    return np.arctan2(fwd[:, 0], fwd[:, 2]).reshape(shape)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


# ------------------------------------------------------------------------------- the library
@dataclass
class _Piece:
    src: AistPiece
    quats: np.ndarray  # (T, 24, 4)
    trans: np.ndarray  # (T, 3)
    joints: np.ndarray  # (T, 24, 3)
    heading: np.ndarray  # (T,)


class DanceLibrary:
    """Real dance pieces to choreograph from (AIST++, glitches handled, floor at y = 0)."""

    def __init__(self, pieces: list[AistPiece]):
        if not pieces:
            raise ValueError("the dance library is empty: no AIST++ piece to dance with")
        self.pieces: list[_Piece] = []
        for pc in pieces:
            q = _aa_to_quat(pc.motion.poses.astype(np.float64).reshape(-1, 24, 3))
            self.pieces.append(
                _Piece(
                    pc,
                    q,
                    pc.motion.trans.astype(np.float64),
                    pc.motion.joints().astype(np.float64),
                    _heading(q[:, 0]),
                )  # fmt: skip
            )
        self.genres = sorted({p.src.genre for p in self.pieces})

    @classmethod
    def from_folder(
        cls, root: str | os.PathLike, exclude_dancers=None, progress: bool = False
    ) -> DanceLibrary:
        from ..ingest.aistpp import load_aistpp

        pieces, _ = load_aistpp(root, exclude_dancers=exclude_dancers, progress=progress)
        return cls(pieces)

    def fitting(self, tempo: float) -> dict[str, list[tuple[int, float, float]]]:
        """Per genre the pieces that fit a song of ``tempo`` BPM: (piece index, song beats per
        dancer beat m, speed factor s = played / danced)."""
        out: dict[str, list[tuple[int, float, float]]] = {}
        for i, p in enumerate(self.pieces):
            for m in _MULTIPLES:
                s = tempo / (p.src.bpm * m)
                if abs(s - 1.0) <= MAX_STRETCH + 1e-9:
                    out.setdefault(p.src.genre, []).append((i, m, s))
                    break
        return out

    def choose_genre(
        self, tempo: float, rng: np.random.Generator
    ) -> tuple[str, list[tuple[int, float, float]]]:
        fits = self.fitting(tempo)
        ok = [
            g for g, lst in sorted(fits.items())
            if sum(self.pieces[i].src.motion.duration for i, _, _ in lst) >= MIN_GENRE_SECONDS
        ]  # fmt: skip
        if not ok:
            ok = sorted(fits)
        if not ok:
            raise ValueError(
                f"no real dance fits a song at {tempo:.1f} BPM (dances at "
                f"{sorted({p.src.bpm for p in self.pieces})} BPM, stretch <= {MAX_STRETCH:.0%}, or half / double time)"
            )
        g = ok[int(rng.integers(len(ok)))]
        return g, fits[g]


_LIBRARIES: dict[tuple[str, tuple[str, ...]], DanceLibrary] = {}


def library_for(root: str | os.PathLike, exclude_dancers=()) -> DanceLibrary:
    """A cached :class:`DanceLibrary` of the folder (read once per process)."""
    key = (str(Path(root).resolve()), tuple(sorted(exclude_dancers or ())))
    if key not in _LIBRARIES:
        _LIBRARIES[key] = DanceLibrary.from_folder(root, exclude_dancers=key[1])
    return _LIBRARIES[key]


# ----------------------------------------------------------------------------- choreography
@dataclass
class _Segment:
    piece: int
    m: float  # song beats per dancer beat
    j0: float  # dancer beat at song beat k0
    k0: float  # first song beat of the segment
    k1: float  # song beat where the next segment takes over
    yaw: float = 0.0  # alignment: rotation about y (radians) ...
    pivot: np.ndarray | None = None  # ... about this xz point of the piece
    shift: np.ndarray | None = None  # then this xz translation


def _dancer_frames(p: _Piece, seg: _Segment, song_beats: np.ndarray) -> np.ndarray:
    j = seg.j0 + (song_beats - seg.k0) / seg.m
    tau = p.src.beat_phase + j * p.src.seconds_per_beat
    return np.clip(tau * FPS, 0.0, len(p.quats) - 1.0)


def _sample(p: _Piece, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo = np.floor(frames).astype(np.int64)
    hi = np.minimum(lo + 1, len(p.quats) - 1)
    w = frames - lo
    q = _slerp(p.quats[lo], p.quats[hi], w[:, None])
    t = p.trans[lo] + w[:, None] * (p.trans[hi] - p.trans[lo])
    return q, t


def _align(q: np.ndarray, t: np.ndarray, seg: _Segment) -> tuple[np.ndarray, np.ndarray]:
    if seg.pivot is None:
        return q, t
    rq = _yaw_quat(np.full(len(q), seg.yaw))
    q = q.copy()
    q[:, 0] = _qmul(rq, q[:, 0])
    c, s = math.cos(seg.yaw), math.sin(seg.yaw)
    x, z = t[:, 0] - seg.pivot[0], t[:, 2] - seg.pivot[1]
    t = t.copy()
    t[:, 0] = c * x + s * z + seg.pivot[0] + seg.shift[0]
    t[:, 2] = -s * x + c * z + seg.pivot[1] + seg.shift[1]
    return q, t


def _body_descriptor(joints: np.ndarray, heading: float) -> np.ndarray:
    """Root-relative joint positions turned to face +z, (24, 3)."""
    rel = joints - joints[0:1]
    c, s = math.cos(-heading), math.sin(-heading)
    x, z = rel[:, 0], rel[:, 2]
    return np.stack([c * x + s * z, rel[:, 1], -s * x + c * z], -1)


def _beat_range(p: _Piece) -> tuple[float, float]:
    """Dancer beats usable in a piece (away from its first and last EDGE_SKIP_S)."""
    spb = p.src.seconds_per_beat
    lo = (EDGE_SKIP_S - p.src.beat_phase) / spb
    hi = (p.src.motion.duration - EDGE_SKIP_S - p.src.beat_phase) / spb
    return lo, hi


def _plan_segments(
    lib: DanceLibrary, fits: list[tuple[int, float, float]], k_start: float, k_end: float,
    rng: np.random.Generator,
) -> list[_Segment]:  # fmt: skip
    """Phrase-by-phrase choice of pieces covering song beats [k_start, k_end]."""
    margin = 1.0  # song beats of dance needed either side of a phrase (blending, extrapolation)
    first_phrase = math.floor(k_start / PHRASE_BEATS) * PHRASE_BEATS
    bounds = list(np.arange(first_phrase, k_end + PHRASE_BEATS, PHRASE_BEATS, dtype=np.float64))
    segs: list[_Segment] = []

    def room(i: int, m: float, j0: float, k0: float, k1: float) -> bool:
        lo, hi = _beat_range(lib.pieces[i])
        return j0 + (k0 - margin - k0) / m >= lo and j0 + (k1 + margin - k0) / m <= hi

    def candidates(k0: float, k1: float) -> list[_Segment]:
        out = []
        for _ in range(CANDIDATES * 4):
            i, m, _s = fits[int(rng.integers(len(fits)))]
            lo, hi = _beat_range(lib.pieces[i])
            need = (k1 - k0 + 2 * margin) / m
            if hi - lo < need:
                continue
            j0 = float(math.ceil(lo + margin / m) + int(rng.integers(max(1, int(hi - lo - need) + 1))))
            if room(i, m, j0, k0, k1):
                out.append(_Segment(i, m, j0, k0, k1))
            if len(out) >= CANDIDATES:
                break
        return out

    for k0, k1 in zip(bounds[:-1], bounds[1:]):
        if segs:
            prev = segs[-1]
            j_next = prev.j0 + (k0 - prev.k0) / prev.m
            if rng.random() < CONTINUE_PROB and room(prev.piece, prev.m, j_next, k0, k1):
                prev.k1 = k1  # the same piece dances on: no join
                continue
        cands = candidates(k0, k1)
        if not cands:  # no piece is long enough for a whole phrase: take the longest that fits
            i, m, _s = max(fits, key=lambda f: lib.pieces[f[0]].src.motion.duration)
            lo, _hi = _beat_range(lib.pieces[i])
            cands = [_Segment(i, m, float(math.ceil(lo + margin / m)), k0, k1)]
        if not segs:
            segs.append(cands[int(rng.integers(len(cands)))])
            continue
        # Closest pose and velocity at the join to the dance so far.
        prev = segs[-1]
        pp = lib.pieces[prev.piece]
        f_prev = _dancer_frames(pp, prev, np.array([k0 - 0.1, k0]))
        jp = pp.joints[np.round(f_prev).astype(int)]
        hp = float(pp.heading[int(round(f_prev[-1]))])
        dp, vp = _body_descriptor(jp[1], hp), _body_descriptor(jp[1], hp) - _body_descriptor(jp[0], hp)
        best, best_cost = None, math.inf
        for c in cands:
            pc = lib.pieces[c.piece]
            fc = _dancer_frames(pc, c, np.array([k0 - 0.1, k0]))
            jc = pc.joints[np.round(fc).astype(int)]
            hc = float(pc.heading[int(round(fc[-1]))])
            dc = _body_descriptor(jc[1], hc)
            vc = dc - _body_descriptor(jc[0], hc)
            cost = float(
                np.linalg.norm(dc - dp, axis=-1).mean() + 2.0 * np.linalg.norm(vc - vp, axis=-1).mean()
            )
            if cost < best_cost:
                best, best_cost = c, cost
        segs.append(best)
    return segs


def _render_segments(
    lib: DanceLibrary, segs: list[_Segment], phi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Quaternions (N, 24, 4) and root (N, 3) of the segments on the frames' song beats ``phi``
    (increasing), each new piece aligned to the dance so far and cross-faded in; also the frames
    of the joins."""
    n = len(phi)
    frames = np.arange(n)
    q_out = np.zeros((n, 24, 4))
    t_out = np.zeros((n, 3))
    joins = []
    for si, seg in enumerate(segs):
        p = lib.pieces[seg.piece]
        lo = -np.inf if si == 0 else seg.k0 - 1.0
        hi = np.inf if si == len(segs) - 1 else seg.k1 + 1.0
        sel = np.nonzero((phi >= lo) & (phi <= hi))[0]
        if len(sel) == 0:
            continue
        q, t = _sample(p, _dancer_frames(p, seg, phi[sel]))
        if si == 0:
            q_out[sel], t_out[sel] = q, t
            continue
        f_join = int(np.clip(np.searchsorted(phi, seg.k0), 0, n - 1))
        # Align: heading and floor position of the new piece at the join = the dance so far.
        q_here, t_here = _sample(p, _dancer_frames(p, seg, phi[f_join : f_join + 1]))
        seg.yaw = float(_heading(q_out[f_join, 0]) - _heading(q_here[0, 0]))
        seg.pivot = t_here[0, [0, 2]].copy()
        seg.shift = t_out[f_join, [0, 2]] - seg.pivot
        q, t = _align(q, t, seg)
        w = _smoothstep((frames[sel] - (f_join - BLEND_FRAMES)) / (2.0 * BLEND_FRAMES))
        before = frames[sel] <= f_join + BLEND_FRAMES  # frames the previous piece still covers
        old_q, old_t = q_out[sel], t_out[sel]
        q_out[sel] = np.where(before[:, None, None], _blend_track(np.where(before[:, None, None], old_q, q), q,
                                                                  np.where(before, w, 1.0)), q)  # fmt: skip
        t_out[sel] = np.where(before[:, None], old_t + w[:, None] * (t - old_t), t)
        joins.append(f_join)
    return q_out, t_out, joins


def _gesture_weights(lines: list[SynthLine], times: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
    """Per frame the weight of arm gestures and of whole-body gestures (smoothstep, rising over
    GESTURE_EASE_S before a keyword line, falling as long after it), and the weighted lines."""
    w_arm = np.zeros(len(times))
    w_body = np.zeros(len(times))
    spans = []
    for ln in lines:
        if ln.gesture is None:
            continue
        rise = _smoothstep((times - (ln.start - GESTURE_EASE_S)) / GESTURE_EASE_S)
        fall = _smoothstep(((ln.end + GESTURE_EASE_S) - times) / GESTURE_EASE_S)
        w = np.minimum(rise, fall)
        if ln.gesture in BODY_GESTURES:
            w_body = np.maximum(w_body, w)
        else:
            w_arm = np.maximum(w_arm, w)
        spans.append((ln, w))
    return w_arm, w_body, spans


def _composite_gestures(
    q: np.ndarray, t: np.ndarray, proc: DanceResult, lines: list[SynthLine], times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The procedural dancer's gesture poses composited onto the real dance (module step 5)."""
    pq = _aa_to_quat(proc.poses.reshape(-1, 24, 3))
    pt = proc.trans.astype(np.float64)
    w_arm, w_body, spans = _gesture_weights(lines, times)
    q, t = q.copy(), t.copy()
    upper = list(UPPER_JOINTS)
    # Arm gestures: the upper body's local rotations.
    wa = np.maximum(w_arm, w_body)
    q[:, upper] = _blend_track(q[:, upper], pq[:, upper], wa)
    # Whole-body gestures: legs too, the root's heading relative to the line's start, its height.
    legs = [j for j in range(1, 24) if j not in upper]
    for _line, w in spans:
        fr = np.nonzero(w > 0)[0]
        if len(fr) == 0:
            continue
        f0 = int(fr[0])
        yaw = float(_heading(q[f0 : f0 + 1, 0])[0] - _heading(pq[f0 : f0 + 1, 0])[0])
        rq = _yaw_quat(np.full(len(fr), yaw))
        root_p = _qmul(rq, pq[fr, 0])
        wf = w[fr]
        q[fr[:, None], legs] = _blend_track(q[fr[:, None], legs], pq[fr[:, None], legs], wf)
        q[fr, 0] = _blend_root(q[fr, 0], root_p, wf)
        # Travel of the procedural dancer from the line's start, turned into the real heading.
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dz = pt[fr, 0] - pt[f0, 0], pt[fr, 2] - pt[f0, 2]
        travel = np.stack([c * dx + s * dz, -s * dx + c * dz], -1)
        real_dxz = t[fr][:, [0, 2]] - t[f0, [0, 2]]
        t[fr[:, None], [0, 2]] = t[f0, [0, 2]] + (1 - wf)[:, None] * real_dxz + wf[:, None] * travel
        t[fr, 1] = (1 - wf) * t[fr, 1] + wf * pt[fr, 1]
    return q, t


def choreograph_real(
    plan: SongPlan, lines: list[SynthLine], rng: np.random.Generator, library: DanceLibrary,
    fps: int = FPS,
) -> DanceResult:  # fmt: skip
    """Dance real AIST++ motion to ``plan`` from the first lyric line to the end of the last bar
    (see the module docstring). ``bar_moves`` holds per bar the (piece name, genre) danced."""
    from ..core.foot_lock import foot_lock
    from ..core.kinematics import smpl_to_joints
    from ..core.motion import foot_contacts
    from .dance import choreograph

    if not lines:
        raise ValueError("choreograph_real needs at least one lyric line: frame 0 is the first line's start")
    if fps != FPS:
        raise ValueError(f"the real dances are {FPS} fps; got fps={fps}")
    r_genre, r_seg, r_proc = (np.random.default_rng(s) for s in np.random.SeedSequence(
        int(rng.integers(2**63))).spawn(3))  # fmt: skip
    t0 = float(lines[0].start)
    num_frames = int(round((plan.music_end - t0) * fps))
    times = t0 + np.arange(num_frames) / fps
    phi = plan.beat_phase(times)
    genre, fits = library.choose_genre(plan.tempo, r_genre)
    segs = _plan_segments(library, fits, float(phi[0]), float(phi[-1]), r_seg)
    q, t, _joins = _render_segments(library, segs, phi)
    proc = choreograph(plan, lines, r_proc, fps=fps)
    q, t = _composite_gestures(q, t, proc, lines, times)
    poses = _quat_to_aa(q).reshape(num_frames, 72)
    poses, t, _ = smooth_pops(poses, t)
    contacts = foot_contacts(smpl_to_joints(poses, t))
    # The dance's own velocity contacts, with the settings LMD-Synth 3 was built with (one pass,
    # fades of at most 0.02 m per frame, no drift split), so the published data regenerates byte
    # for byte.
    poses, t = foot_lock(
        poses,
        t,
        contacts.astype(np.float64),
        kinematic_contacts=False,
        max_blend_speed=0.02,
        max_drift=None,
    )
    joints = smpl_to_joints(poses, t)
    c = foot_contacts(joints)
    planted = np.stack([np.maximum(c[:, 0], c[:, 2]), np.maximum(c[:, 1], c[:, 3])], -1) > 0.5
    bar_moves: list = []
    n_bars = plan.num_bars
    for b in range(n_bars):
        k = b * BEATS_PER_BAR
        seg = next((s for s in segs if s.k0 <= k < s.k1), None)
        bar_moves.append(None if seg is None or k < phi[0] - BEATS_PER_BAR
                         else (library.pieces[seg.piece].src.name, genre))  # fmt: skip
    label = proc.gesture.copy()
    return DanceResult(poses=poses, trans=t, t0=t0, planted=planted, gesture=label, bar_moves=bar_moves)


__all__ = ["DanceLibrary", "choreograph_real", "library_for"]
