"""Dance metrics on joint positions: FID_k / FID_g, Div_k / Div_g, BAS, PFC and foot sliding.

Every function takes SMPL joint positions ``(T, 24, 3)`` — metres, y-up, ground at y = 0, in the
joint order of :mod:`justlmd.lmd_dataset.core.skeleton` — and returns plain numbers. Conventions (they decide
whether figures are comparable, so they are spelled out here and in each docstring):

* **Frame rate.** Everything is computed at the motion's own rate, ``fps`` (30 for JustLMD).
  The AIST++ reference code hard-codes 60 fps (``frame_time = 1/60``) for the kinetic features;
  pass ``fps=60`` to reproduce that constant on any data. ``faithful=True`` (``justlmd evaluate
  --faithful``) does **not** do that: it runs the kinetic features at the data's ``fps``, not at
  the reference's 1/60 s. FID_k / Div_k hardly notice, since both sets are z-scored by the real
  set's per-dimension statistics (identical with the corrected acceleration; within ~6e-5
  relative with the faithful term, which is not a pure rescaling), but the raw kinetic features
  differ (the speed terms by ``(60 / fps)²``). Frame-based quantities (BAS's σ, the
  motion-beat detectors, PFC's per-frame foot displacement) are in frames of the input.
* **Root.** Like the reference ``calc_and_save_feats``, the feature extractors first subtract the
  pelvis position of frame 0 from every joint. Only the faithful (buggy) acceleration term and
  nothing else depends on it; the other features are translation invariant.
* **Kinetic features** (72 = 24 joints x [horizontal kinetic energy, vertical kinetic energy,
  energy expenditure]), per AIST++/Bailando ``extract_kinetic_features``: velocities averaged
  over a +-2-frame window, squared and averaged over frames; the acceleration magnitude likewise.
  The reference's acceleration has an operator-precedence bug, ``v1 = (p[i] - p[i-1] / dt)``
  instead of ``(p[i] - p[i-1]) / dt``, which makes the term depend on absolute position and
  dominate the feature. We compute the corrected term by default; ``faithful=True`` reproduces
  the bug for comparison with published FID_k figures.
* **Geometric features** (32 booleans averaged over frames), the Müller et al. relational
  features exactly as AIST++'s ``ManualFeatures`` lists them (joints, planes, angle ranges, and
  thresholds in multiples of the SMPL humerus length, shoulder width and hip width — the
  reference's constants). The reference turns per-frame displacement into velocity with a fixed
  ``1/120`` s (fairmotion's default, never overridden); we divide by the real frame time
  ``1/fps`` by default and by ``1/120`` with ``faithful=True``. Two quirks of the reference are
  kept in both modes, because FID_g figures mean exactly that computation: its ``move``
  features ignore their fourth joint (they measure the third joint's velocity relative to the
  first along first -> second, so the two "hand moving up" features are one and the same chest
  feature), and the left/right pairs of ``nmove`` and ``plane`` features use mirrored plane
  normals, so a symmetric pose does not give symmetric values (standing still gives
  ``r_ankle_off_l_leg_plane = 0`` but ``l_ankle_off_r_leg_plane = 1``). Feature names
  (:data:`GEOMETRIC_FEATURE_NAMES`) describe what is computed, not the intent.
* **FID** normalises both feature sets with the real set's mean and standard deviation
  (Bailando ``quantized_metrics``); **Div** is the mean pairwise Euclidean distance of the
  generated features after that same normalisation (Bailando reports ``div_k``/``div_m`` this
  way), so Div of the real set and of a model are on one scale. One deliberate difference: a
  dimension whose real-set std is zero (std < 1e-8; common for the boolean geometric features
  of small sets) is floored to a scale of 1, i.e. only centred, where Bailando divides by
  ``std + 1e-10`` and its FID_g / Div_g explode (any generated deviation on that dimension is
  multiplied by 1e10). Figures from such sets are therefore not comparable with Bailando's.
* **BAS** defaults to Bailando's direction (mean over *music* beats of exp(-d²/2σ²), σ = 3
  frames, d = distance to the nearest motion beat); ``direction="motion"`` averages over motion
  beats instead, as FACT does. The motion beats are, by default, Bailando's detector: local
  minima of the Gaussian-smoothed (σ = 5 frames) mean joint speed — so ``direction="motion"``
  alone is Bailando's detector with FACT's averaging, neither paper's exact score. FACT detects
  beats with ``argrelextrema(order=10)`` on the *unsmoothed* summed joint speed;
  ``beat_detector="fact"`` selects that detector (:func:`fact_motion_beat_frames`), and with
  ``direction="motion"`` gives FACT's BAS. EDGE published no BAS code.
* **PFC** is EDGE's physical foot contact score (``calc_physical_score``), ``x 10^4`` included.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.ndimage import gaussian_filter
from scipy.signal import argrelextrema
from scipy.spatial.distance import pdist

from .gestures import PRESENCE, _check_joints, gesture_presence, gesture_scores
from .keywords import KEYWORDS, keyword_of
from .skeleton import FOOT_JOINTS, FPS, NUM_JOINTS, WINDOW_FRAMES

__all__ = [
    "GEOMETRIC_FEATURE_NAMES",
    "beat_lock_or_nan",
    "fid_and_diversity",
    "root_turn_per_frame",
    "segments",
    "METRIC_KEYS",
    "beat_align_score",
    "beat_f_measure",
    "beat_lock",
    "diversity",
    "phase_locking",
    "evaluate_motion_set",
    "fid_g",
    "fid_k",
    "foot_slide_pairs",
    "foot_sliding",
    "format_table",
    "frechet_distance",
    "geometric_features",
    "fact_motion_beat_frames",
    "kinetic_features",
    "lyric_gesture_accuracy",
    "lyric_gesture_hits",
    "motion_beat_frames",
    "normalize_features",
    "physical_foot_contact",
]

METRIC_KEYS: tuple[str, ...] = ("fid_k", "fid_g", "div_k", "div_g", "bas", "pfc")
KINETIC_WINDOW = 2  # frames either side over which the reference averages velocities
BAS_SIGMA = 3.0  # frames; Bailando divides by 2 * 9
MOTION_BEAT_SMOOTHING = 5.0  # frames, the σ of the Gaussian on the mean joint speed
FACT_BEAT_ORDER = 10  # frames either side a FACT motion beat must be the strict minimum of
BEAT_DETECTORS = ("bailando", "fact")
# Body lengths of the reference ``ManualFeatures``: distances between SMPL rest joints
# (l_shoulder-l_elbow, l_shoulder-r_shoulder, l_hip-r_hip), metres.
_L_SHOULDER = np.array([1.99113488e-01, 2.36807942e-01, -1.80702247e-02])
HUMERUS_LENGTH = float(
    np.linalg.norm(_L_SHOULDER - np.array([4.54445392e-01, 2.21158922e-01, -4.10167128e-02]))
)
SHOULDER_WIDTH = float(
    np.linalg.norm(_L_SHOULDER - np.array([-1.91692337e-01, 2.36928746e-01, -1.23055102e-02]))
)
HIP_WIDTH = float(
    np.linalg.norm(
        np.array([5.64076714e-02, -3.23069185e-01, 1.09197125e-02])
        - np.array([-6.24834076e-02, -3.31302464e-01, 1.50412619e-02])
    )
)
_REFERENCE_GEOMETRIC_RATE = 120.0  # 1 / time_per_frame in the reference's velocity helpers
_STD_FLOOR = 1e-8

# SMPL joint indices under the reference's names.
_J = {
    "root": 0, "lhip": 1, "rhip": 2, "belly": 3, "lknee": 4, "rknee": 5, "spine": 6, "lankle": 7,
    "rankle": 8, "chest": 9, "ltoes": 10, "rtoes": 11, "neck": 12, "linshoulder": 13,
    "rinshoulder": 14, "head": 15, "lshoulder": 16, "rshoulder": 17, "lelbow": 18, "relbow": 19,
    "lwrist": 20, "rwrist": 21, "lhand": 22, "rhand": 23,
}  # fmt: skip

# (kind, joints, threshold or angle range); thresholds in units of (hl, sw, hw) given as a
# (multiple, length-name) pair. Order and content follow the reference ``extract_manual_features``.
_GEOMETRIC_SPEC: tuple[tuple[str, str, tuple[str, ...], object], ...] = (
    ("r_wrist_vel_torso_normal", "nmove", ("neck", "rhip", "lhip", "rwrist"), (1.8, "hl")),
    ("l_wrist_vel_torso_normal", "nmove", ("neck", "lhip", "rhip", "lwrist"), (1.8, "hl")),
    ("r_hand_above_neck", "nplane", ("chest", "neck", "neck", "rwrist"), (0.2, "hl")),
    ("l_hand_above_neck", "nplane", ("chest", "neck", "neck", "lwrist"), (0.2, "hl")),
    ("chest_vel_up_a", "move", ("belly", "chest", "chest", "rwrist"), (1.8, "hl")),
    ("chest_vel_up_b", "move", ("belly", "chest", "chest", "lwrist"), (1.8, "hl")),
    ("r_elbow_bent", "angle", ("relbow", "rshoulder", "relbow", "rwrist"), (0.0, 110.0)),
    ("l_elbow_bent", "angle", ("lelbow", "lshoulder", "lelbow", "lwrist"), (0.0, 110.0)),
    ("hands_apart", "nplane", ("lshoulder", "rshoulder", "lwrist", "rwrist"), (2.5, "sw")),
    ("r_wrist_vel_from_l_wrist", "move", ("lwrist", "rwrist", "rwrist", "lwrist"), (1.4, "hl")),
    ("l_wrist_vel_r_wrist_to_root", "move", ("rwrist", "root", "lwrist", "root"), (1.4, "hl")),
    ("r_wrist_vel_l_wrist_to_root", "move", ("lwrist", "root", "rwrist", "root"), (1.4, "hl")),
    ("r_hand_fast", "fast", ("rwrist",), (2.5, "hl")),
    ("l_hand_fast", "fast", ("lwrist",), (2.5, "hl")),
    ("r_ankle_off_l_leg_plane", "plane", ("root", "lhip", "ltoes", "rankle"), (0.38, "hl")),
    ("l_ankle_off_r_leg_plane", "plane", ("root", "rhip", "rtoes", "lankle"), (0.38, "hl")),
    ("r_foot_raised", "nplane", ("zero", "y_unit", "y_min", "rankle"), (1.2, "hl")),
    ("l_foot_raised", "nplane", ("zero", "y_unit", "y_min", "lankle"), (1.2, "hl")),
    ("feet_apart", "nplane", ("lhip", "rhip", "lankle", "rankle"), (2.1, "hw")),
    ("r_knee_bent", "angle", ("rknee", "rhip", "rknee", "rankle"), (0.0, 110.0)),
    ("l_knee_bent", "angle", ("lknee", "lhip", "lknee", "lankle"), (0.0, 110.0)),
    ("r_foot_fast", "fast", ("rankle",), (2.5, "hl")),
    ("l_foot_fast", "fast", ("lankle",), (2.5, "hl")),
    ("r_arm_raised", "angle", ("neck", "root", "rshoulder", "relbow"), (25.0, 180.0)),
    ("l_arm_raised", "angle", ("neck", "root", "lshoulder", "lelbow"), (25.0, 180.0)),
    ("r_leg_raised", "angle", ("neck", "root", "rhip", "rknee"), (50.0, 180.0)),
    ("l_leg_raised", "angle", ("neck", "root", "lhip", "lknee"), (50.0, 180.0)),
    ("root_off_ankles_neck_plane", "plane", ("rankle", "neck", "lankle", "root"), (0.5, "hl")),
    ("torso_horizontal", "angle", ("neck", "root", "zero", "y_unit"), (70.0, 110.0)),
    ("r_hand_low", "nplane", ("zero", "minus_y_unit", "y_min", "rwrist"), (-1.2, "hl")),
    ("l_hand_low", "nplane", ("zero", "minus_y_unit", "y_min", "lwrist"), (-1.2, "hl")),
    ("root_fast", "fast", ("root",), (2.3, "hl")),
)
GEOMETRIC_FEATURE_NAMES: tuple[str, ...] = tuple(s[0] for s in _GEOMETRIC_SPEC)
_LENGTHS = {"hl": HUMERUS_LENGTH, "sw": SHOULDER_WIDTH, "hw": HIP_WIDTH}


class MetricInputError(ValueError):
    """Joint positions or beats that a metric cannot use (the message names the input)."""


# --------------------------------------------------------------------------------------------
# input checks


def _as_joints(joints, name: str = "joints", min_frames: int = 1) -> np.ndarray:
    arr = joints.detach().cpu().numpy() if hasattr(joints, "detach") else np.asarray(joints)
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3):
        raise MetricInputError(f"{name}: expected joint positions of shape (T, 24, 3), got {arr.shape}")
    if arr.shape[0] < min_frames:
        raise MetricInputError(f"{name}: needs at least {min_frames} frames, got {arr.shape[0]}")
    arr = arr.astype(np.float64)
    bad = ~np.isfinite(arr).all(axis=(1, 2))
    if bad.any():
        raise MetricInputError(
            f"{name}: joint positions are not finite (NaN or inf) at frame {int(np.argmax(bad))}"
        )
    return arr


def _check_fps(fps: float) -> float:
    if isinstance(fps, bool) or not (isinstance(fps, numbers.Real) and math.isfinite(fps) and fps > 0):
        raise MetricInputError(f"fps must be a positive number, got {fps!r}")
    return float(fps)


def _root_relative(j: np.ndarray) -> np.ndarray:
    # The reference subtracts frame 0's pelvis from every joint before extracting features.
    return j - j[:1, :1, :]


# --------------------------------------------------------------------------------------------
# kinetic features


def _window_mean(values: np.ndarray, first: int, last: int, num_out: int, window: int) -> np.ndarray:
    """Mean of ``values[k - first]`` over ``k`` in ``[max(first, i - w), min(last, i + w)]`` for each
    output frame ``i = 1 .. num_out`` (the reference's clipped sliding window), via cumulative sums."""
    csum = np.concatenate([np.zeros_like(values[:1]), np.cumsum(values, axis=0)], axis=0)
    i = np.arange(1, num_out + 1)
    lo = np.maximum(first, i - window)
    hi = np.minimum(last, i + window)
    count = (hi - lo + 1).astype(np.float64)
    total = csum[hi - first + 1] - csum[lo - first]
    return total / count.reshape(-1, *([1] * (values.ndim - 1)))


def kinetic_features(joints, fps: float = FPS, faithful: bool = False) -> np.ndarray:
    """The 72 kinetic features of AIST++/Bailando (``extract_kinetic_features``), float64.

    Layout: joint-major, ``[3 j + 0]`` mean squared horizontal (x, z) speed, ``[3 j + 1]`` mean
    squared vertical (y) speed, both in m²/s²; ``[3 j + 2]`` mean acceleration magnitude, m/s².
    For frames ``i = 1 .. T-1`` the velocity is the mean of the frame-to-frame displacements
    ``p[k] - p[k-1]`` over ``k`` in ``[i-2, i+2]`` (clipped to the clip) divided by ``1/fps``;
    the acceleration is the norm of the mean of ``(v[k+1] - v[k]) / dt`` over the same clipped
    window; each quantity is summed over ``i`` and divided by ``T - 1``.

    Args:
        joints: (T, 24, 3) positions, metres, y-up; T >= 3.
        fps: frame rate of ``joints``. The reference hard-codes 60: pass 60 to mimic it.
        faithful: reproduce the reference's precedence bug in the acceleration,
            ``v1 = p[k] - p[k-1] / dt`` (then position-dependent: a still joint at ``c`` relative
            to frame 0's pelvis reads ``|c| * fps * (fps - 1)``). Default: the corrected term.
            It does not change the frame time: ``dt`` stays ``1 / fps``, not the reference's
            1/60 s (pass ``fps=60`` for that).
    Returns:
        (72,) float64.
    """
    fps = _check_fps(fps)
    p = _root_relative(_as_joints(joints, min_frames=3))
    dt = 1.0 / fps
    num = p.shape[0]
    disp = p[1:] - p[:-1]  # disp[k-1] = p[k] - p[k-1], k = 1 .. T-1
    vel = _window_mean(disp, 1, num - 1, num - 1, KINETIC_WINDOW) / dt  # (T-1, 24, 3)
    horizontal = (vel[..., 0] ** 2 + vel[..., 2] ** 2).mean(axis=0)
    vertical = (vel[..., 1] ** 2).mean(axis=0)
    v2 = (p[2:] - p[1:-1]) / dt  # for k = 1 .. T-2
    v1 = (p[1:-1] - p[:-2] / dt) if faithful else (p[1:-1] - p[:-2]) / dt
    acc = (v2 - v1) / dt
    acc_mean = _window_mean(acc, 1, num - 2, num - 1, KINETIC_WINDOW)
    expenditure = np.linalg.norm(acc_mean, axis=-1).mean(axis=0)
    return np.stack([horizontal, vertical, expenditure], axis=-1).reshape(-1)


# --------------------------------------------------------------------------------------------
# geometric (Müller) features


def _points(p: np.ndarray, name: str) -> np.ndarray:
    """Positions (F, 3) of a named joint or of the reference's pseudo-points for frames ``p``."""
    n = p.shape[0]
    if name == "zero":
        return np.zeros((n, 3))
    if name == "y_unit":
        return np.tile([0.0, 1.0, 0.0], (n, 1))
    if name == "minus_y_unit":
        return np.tile([0.0, -1.0, 0.0], (n, 1))
    if name == "y_min":
        out = np.zeros((n, 3))
        out[:, 1] = p[:, :, 1].min(axis=1)
        return out
    return p[:, _J[name]]


def _project(vec: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Signed length of ``vec`` along ``direction`` (rows); NaN where the direction vanishes so the
    comparison that follows is False, as with the reference's division by a zero norm."""
    norm = np.linalg.norm(direction, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 1e-12, np.einsum("ij,ij->i", vec, direction) / norm, np.nan)


def geometric_features(joints, fps: float = FPS, faithful: bool = False) -> np.ndarray:
    """The 32 boolean relational features of Müller et al. as AIST++/Bailando compute them
    (``extract_manual_features``), each averaged over frames 1 .. T-1: values in [0, 1].

    Names and order: :data:`GEOMETRIC_FEATURE_NAMES`. Thresholds are multiples of
    :data:`HUMERUS_LENGTH`, :data:`SHOULDER_WIDTH`, :data:`HIP_WIDTH` (the reference's SMPL
    rest-pose lengths, metres; velocity thresholds in those lengths per second).

    Args:
        joints: (T, 24, 3) positions, metres, y-up; T >= 2.
        fps: frame rate; velocities are displacement x ``fps`` (m/s).
        faithful: turn displacements into velocities with the reference's fixed 1/120 s instead
            (per-frame displacement x 120 whatever the data rate), for comparability with
            published FID_g figures.
    Returns:
        (32,) float64.
    """
    fps = _check_fps(fps)
    p = _root_relative(_as_joints(joints, min_frames=2))
    rate = _REFERENCE_GEOMETRIC_RATE if faithful else fps
    cur, prev = p[1:], p[:-1]
    out = np.empty(len(_GEOMETRIC_SPEC))
    for n, (_, kind, names, param) in enumerate(_GEOMETRIC_SPEC):
        if kind == "angle":
            lo, hi = param
        else:
            mult, length = param
            thr = mult * _LENGTHS[length]
        pts = [_points(cur, j) for j in names]
        if kind == "plane":  # distance of p4 from the plane (p1, p2, p3), normal (p3 - p1) x (p2 - p1)
            a, b, c, q = pts
            value = _project(q - a, np.cross(c - a, b - a)) > thr
        elif kind == "nplane":  # distance of p4 from the plane through p3 with normal p2 - p1
            n1, n2, a, q = pts
            value = _project(q - a, n2 - n1) > thr
        elif kind == "angle":  # angle between p2 - p1 and p4 - p3 strictly inside (lo, hi) degrees
            j1, j2, k1, k2 = pts
            u, w = j2 - j1, k2 - k1
            denom = np.linalg.norm(u, axis=-1) * np.linalg.norm(w, axis=-1)
            with np.errstate(invalid="ignore", divide="ignore"):
                cos = np.where(denom > 1e-12, np.einsum("ij,ij->i", u, w) / denom, np.nan)
            ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
            value = (ang > lo) & (ang < hi)
        elif kind == "move":  # velocity of p3 relative to p1 along p1 -> p2 (the reference drops p4)
            j1, j2, q = pts[0], pts[1], pts[2]
            j1p, qp = _points(prev, names[0]), _points(prev, names[2])
            value = _project((q - j1) - (qp - j1p), j2 - j1) * rate > thr
        elif kind == "nmove":  # velocity of p4 relative to p1 along the normal (p3 - p1) x (p2 - p1)
            j1, j2, j3, q = pts
            j1p, qp = _points(prev, names[0]), _points(prev, names[3])
            value = _project((q - j1) - (qp - j1p), np.cross(j3 - j1, j2 - j1)) * rate > thr
        elif kind == "fast":
            (q,) = pts
            value = np.linalg.norm(q - _points(prev, names[0]), axis=-1) * rate > thr
        else:  # pragma: no cover - the table above is fixed
            raise AssertionError(kind)
        out[n] = float(np.mean(value))
    return out


# --------------------------------------------------------------------------------------------
# distribution metrics


def _as_feature_matrix(feats, name: str) -> np.ndarray:
    arr = np.asarray(feats, dtype=np.float64)
    if arr.ndim != 2:
        raise MetricInputError(f"{name}: expected a feature matrix (N, D), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise MetricInputError(
            f"{name}: features are not finite (row {int(np.argmax(~np.isfinite(arr).all(1)))})"
        )
    return arr


def normalize_features(real_feats, gen_feats) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Z-score both sets with the real set's per-dimension mean and (population) std.

    The reference divides by ``std + 1e-10``; a dimension that never varies in the real set
    (common for boolean features of small sets) would then be multiplied by ~1e10. Here such
    dimensions (std < 1e-8) are only centred. Returns (real_z, gen_z, mean, scale).
    """
    real = _as_feature_matrix(real_feats, "real features")
    gen = _as_feature_matrix(gen_feats, "generated features")
    if real.shape[1] != gen.shape[1]:
        raise MetricInputError(f"feature sizes differ: real {real.shape[1]}, generated {gen.shape[1]}")
    mean = real.mean(axis=0)
    std = real.std(axis=0)
    scale = np.where(std < _STD_FLOOR, 1.0, std)
    return (real - mean) / scale, (gen - mean) / scale, mean, scale


def frechet_distance(real_feats, gen_feats) -> float:
    """Fréchet distance between Gaussians fitted to two feature sets (N, D) and (M, D), N, M >= 2:
    ``|mu_r - mu_g|² + tr(S_r + S_g - 2 (S_r S_g)^½)`` with sample covariances. No normalisation
    here (see :func:`fid_k`). Clamped at 0 against round-off (the exact value is >= 0)."""
    real = _as_feature_matrix(real_feats, "real features")
    gen = _as_feature_matrix(gen_feats, "generated features")
    if real.shape[1] != gen.shape[1]:
        raise MetricInputError(f"feature sizes differ: real {real.shape[1]}, generated {gen.shape[1]}")
    if real.shape[0] < 2 or gen.shape[0] < 2:
        raise MetricInputError(
            f"FID needs at least 2 samples per set, got real {real.shape[0]}, generated {gen.shape[0]}"
        )
    mu1, mu2 = real.mean(axis=0), gen.mean(axis=0)
    s1 = np.atleast_2d(np.cov(real, rowvar=False))
    s2 = np.atleast_2d(np.cov(gen, rowvar=False))
    # tr((S1 S2)^1/2) = sum of sqrt(eig(S1^1/2 S2 S1^1/2)), a symmetric PSD matrix: stable even when
    # both covariances are singular (fewer clips than dimensions), where scipy's sqrtm of the
    # non-symmetric product warns and loses accuracy.
    w, v = np.linalg.eigh(s1)
    root1 = (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T
    inner = root1 @ s2 @ root1
    tr_covmean = float(np.sqrt(np.clip(np.linalg.eigvalsh((inner + inner.T) / 2.0), 0.0, None)).sum())
    diff = mu1 - mu2
    value = float(diff @ diff + np.trace(s1) + np.trace(s2) - 2.0 * tr_covmean)
    return max(value, 0.0)


def diversity(feats, mean=None, std=None) -> float:
    """Mean Euclidean distance over all unordered pairs of the rows of ``feats`` (N, D), N >= 2.

    With ``mean`` and ``std`` (the real set's statistics, e.g. from :func:`normalize_features`)
    the rows are z-scored first, which is how Bailando reports Div_k / Div_g."""
    x = _as_feature_matrix(feats, "features")
    if x.shape[0] < 2:
        raise MetricInputError(f"diversity needs at least 2 samples, got {x.shape[0]}")
    if (mean is None) != (std is None):
        raise MetricInputError("diversity: give both mean and std, or neither")
    if mean is not None:
        x = (x - np.asarray(mean, dtype=np.float64)) / np.asarray(std, dtype=np.float64)
    return float(pdist(x, metric="euclidean").mean())


def _feature_set(joints_list, name: str, fn, fps: float, faithful: bool) -> np.ndarray:
    if isinstance(joints_list, np.ndarray) and joints_list.ndim == 3:
        raise MetricInputError(
            f"{name}: expected a list of (T, 24, 3) clips, got one array {joints_list.shape}"
        )
    feats = []
    for i, j in enumerate(joints_list):
        try:
            feats.append(fn(j, fps=fps, faithful=faithful))
        except MetricInputError as exc:
            raise MetricInputError(f"{name}[{i}]: {exc}") from None
    if not feats:
        raise MetricInputError(f"{name}: no clips")
    return np.stack(feats)


def _fid(real_joints_list, gen_joints_list, fn, fps, faithful) -> float:
    real = _feature_set(real_joints_list, "real", fn, fps, faithful)
    gen = _feature_set(gen_joints_list, "generated", fn, fps, faithful)
    real_z, gen_z, _, _ = normalize_features(real, gen)
    return frechet_distance(real_z, gen_z)


def fid_and_diversity(
    real_joints_list: Sequence, gen_joints_list: Sequence, fps: float = FPS, faithful: bool = False
) -> dict[str, float]:
    """``fid_k``, ``fid_g``, ``div_k``, ``div_g`` of the generated clips and ``div_k_real``,
    ``div_g_real`` of the real ones, every feature z-scored by the real set's statistics (the
    "how human" protocol of DESIGN §8): each clip's features computed once."""
    out: dict[str, float] = {}
    for key, fn in (("k", kinetic_features), ("g", geometric_features)):
        real = _feature_set(real_joints_list, "real", fn, fps, faithful)
        gen = _feature_set(gen_joints_list, "generated", fn, fps, faithful)
        real_z, gen_z, mean, std = normalize_features(real, gen)
        out[f"fid_{key}"] = frechet_distance(real_z, gen_z)
        out[f"div_{key}"] = diversity(gen, mean, std)
        out[f"div_{key}_real"] = diversity(real, mean, std)
    return out


def segments(joints, frames: int = WINDOW_FRAMES) -> list[np.ndarray]:
    """Consecutive non-overlapping clips of ``frames`` frames of a (T, 24, 3) motion (a shorter
    tail is dropped): the 5 s segments the set metrics are computed on."""
    p = _as_joints(joints)
    return [p[s : s + frames] for s in range(0, p.shape[0] - frames + 1, frames)]


def root_turn_per_frame(poses) -> np.ndarray:
    """(T-1,) degrees the root (global orientation, the first 3 axis-angle values of SMPL
    ``poses`` (T, 72)) turns from each frame to the next."""
    from scipy.spatial.transform import Rotation

    aa = np.asarray(poses, dtype=np.float64)
    if aa.ndim != 2 or aa.shape[1] < 3:
        raise MetricInputError(f"poses must be (T, 72) SMPL axis-angle, got shape {aa.shape}")
    q = Rotation.from_rotvec(aa[:, :3]).as_quat()
    return np.degrees(2.0 * np.arccos(np.abs((q[1:] * q[:-1]).sum(-1)).clip(max=1.0)))


def fid_k(
    real_joints_list: Sequence, gen_joints_list: Sequence, fps: float = FPS, faithful: bool = False
) -> float:
    """FID on :func:`kinetic_features`, both sets z-scored by the real set's statistics.
    Each list holds (T, 24, 3) clips (lengths may differ); at least 2 clips per list."""
    return _fid(real_joints_list, gen_joints_list, kinetic_features, fps, faithful)


def fid_g(
    real_joints_list: Sequence, gen_joints_list: Sequence, fps: float = FPS, faithful: bool = False
) -> float:
    """FID on :func:`geometric_features`, both sets z-scored by the real set's statistics."""
    return _fid(real_joints_list, gen_joints_list, geometric_features, fps, faithful)


# --------------------------------------------------------------------------------------------
# beat alignment


def motion_beat_frames(joints, smoothing: float = MOTION_BEAT_SMOOTHING) -> np.ndarray:
    """Bailando's kinematic beats (B,) int64: frames ``t`` where the mean joint speed ``|p[t+1] - p[t]|``
    (averaged over the 24 joints), smoothed by a Gaussian of σ = ``smoothing`` frames
    (``scipy.ndimage.gaussian_filter``, reflecting edges), has a strict local minimum
    (``argrelextrema(..., np.less)``; the clip's ends never count). Frames of the input's rate."""
    p = _as_joints(joints, min_frames=2)
    speed = np.linalg.norm(p[1:] - p[:-1], axis=-1).mean(axis=1)
    smooth = gaussian_filter(speed, smoothing)
    return argrelextrema(smooth, np.less)[0].astype(np.int64)


def fact_motion_beat_frames(joints, order: int = FACT_BEAT_ORDER) -> np.ndarray:
    """FACT's kinematic beats (B,) int64 (AIST++ ``motion_peak_onehot``): frames ``t`` where the
    *unsmoothed* envelope ``e[t] = sum_j |p[t, j] - p[t-1, j]|`` (``e[0] = 0``) is strictly below
    every value within ``order`` frames either side (``argrelextrema(e, np.less, order=10)``;
    FACT's comment: "10 for 60FPS" — ``order`` is in frames of the input, it is not rescaled).
    Index ``t`` is the later frame of the displacement, one more than in
    :func:`motion_beat_frames` for the same minimum."""
    if isinstance(order, bool) or not isinstance(order, numbers.Integral) or order < 1:
        raise MetricInputError(f"order must be a whole number of frames >= 1, got {order!r}")
    p = _as_joints(joints, min_frames=2)
    envelope = np.zeros(p.shape[0])
    envelope[1:] = np.linalg.norm(p[1:] - p[:-1], axis=-1).sum(axis=1)
    return argrelextrema(envelope, np.less, axis=0, order=int(order))[0].astype(np.int64)


def beat_align_score(
    joints,
    music_beat_frames,
    fps: float = FPS,
    sigma: float = BAS_SIGMA,
    direction: str = "music",
    beat_detector: str = "bailando",
) -> float:
    """Beat align score in [0, 1].

    ``direction="music"`` (Bailando, the default): the mean over music beats ``b`` of
    ``exp(-d(b)² / (2 σ²))``, ``d(b)`` the distance in frames to the nearest motion beat.
    ``direction="motion"`` (FACT's averaging): the mean over motion beats of the same kernel
    with ``d`` the distance to the nearest music beat. σ = 3 frames (σ² = 9) as in Bailando and
    FACT; it is in frames of the motion's rate, so at 30 fps it tolerates twice the time offset
    it does at 60 fps.

    ``beat_detector`` picks the motion beats: ``"bailando"`` (default, :func:`motion_beat_frames`:
    minima of the σ = 5 smoothed mean joint speed) or ``"fact"`` (:func:`fact_motion_beat_frames`:
    ``argrelextrema(order=10)`` on the unsmoothed speed). FACT's own score is
    ``direction="motion", beat_detector="fact"``; ``direction="motion"`` with the default
    detector mixes Bailando's detector with FACT's averaging. EDGE published no BAS code.

    Music beats are frame indices at the motion's rate (``justlmd.lmd_dataset.core.music.beat_frames`` gives
    them at 30 fps); beats outside the clip's frames ``[0, T)`` are ignored (Bailando truncates
    its beat track one frame shorter, to the length of the speed signal; we keep a beat on the
    last frame). With no motion beat (a still clip) the score is 0. ``fps`` is only checked:
    every distance is in frames.
    """
    _check_fps(fps)
    if direction not in ("music", "motion"):
        raise MetricInputError(f"direction must be 'music' or 'motion', got {direction!r}")
    if beat_detector not in BEAT_DETECTORS:
        raise MetricInputError(f"beat_detector must be one of {BEAT_DETECTORS}, got {beat_detector!r}")
    if not (sigma > 0 and math.isfinite(sigma)):
        raise MetricInputError(f"sigma must be a positive number of frames, got {sigma!r}")
    p = _as_joints(joints, min_frames=2)
    music = np.asarray(music_beat_frames, dtype=np.float64).reshape(-1)
    if not np.isfinite(music).all():
        raise MetricInputError("music beat frames are not finite")
    music = music[(music >= 0) & (music < p.shape[0])]
    if music.size == 0:
        raise MetricInputError(f"no music beats within the motion's frames [0, {p.shape[0]})")
    detect = fact_motion_beat_frames if beat_detector == "fact" else motion_beat_frames
    motion = detect(p).astype(np.float64)
    if motion.size == 0:
        return 0.0
    ref, other = (music, motion) if direction == "music" else (motion, music)
    d = np.abs(ref[:, None] - other[None, :]).min(axis=1)
    return float(np.mean(np.exp(-(d**2) / (2.0 * sigma**2))))


def beat_lock(joints, music_beat_frames, min_motion_beats: int = 4, beat_detector: str = "bailando") -> float:
    """Phase-locking value (PLV) of the motion beats to a music beat grid, in [0, 1].

    For each motion beat (:func:`motion_beat_frames`, σ = 5 frames) inside the grid's span, its
    phase ``φ = (m - b_k) / (b_{k+1} - b_k)`` in the music-beat interval ``[b_k, b_{k+1})``
    that contains it; PLV = ``|mean exp(2πiφ)|``. 1 when every motion beat falls at the same
    phase of the beat (on it, in half time, or at a steady syncopation); about
    ``1 / sqrt(#motion beats)`` for unrelated motion. Tempo-independent, unlike BAS, whose
    own-vs-other ratio has a low ceiling on fast music (``DESIGN.md`` §6). The baseline is the
    same dance against another song's grid over the same span.

    Args:
        joints: ``(T, 24, 3)`` positions, metres.
        music_beat_frames: beat positions in frames of the motion's rate (may be fractional,
            e.g. exact chart beats ``seconds * 30``), increasing.
        min_motion_beats: fewer motion beats inside the grid give NaN (no estimate).
        beat_detector: ``"bailando"`` (default, as above) or ``"fact"``
            (:func:`fact_motion_beat_frames`), as in :func:`beat_align_score`: a check that does
            not share the detector a method aims at (the pipeline's beat snapping aims at
            Bailando's).
    """
    if beat_detector not in BEAT_DETECTORS:
        raise MetricInputError(f"beat_detector must be one of {BEAT_DETECTORS}, got {beat_detector!r}")
    p = _as_joints(joints, min_frames=2)
    beats = np.asarray(music_beat_frames, dtype=np.float64).reshape(-1)
    if not np.isfinite(beats).all():
        raise MetricInputError("music beat frames are not finite")
    if beats.size < 2 or np.any(np.diff(beats) <= 0):
        raise MetricInputError("music beat frames must be at least two increasing positions")
    detect = fact_motion_beat_frames if beat_detector == "fact" else motion_beat_frames
    return phase_locking(detect(p).astype(np.float64), beats, min_motion_beats)


def beat_lock_or_nan(
    joints, music_beat_frames, margin: float = 30.0, beat_detector: str = "bailando"
) -> float:
    """:func:`beat_lock` to the grid's beats within ``margin`` frames of the motion (the grid may
    start before and end after it), NaN when fewer than two are left (a clip without a grid)."""
    p = _as_joints(joints, min_frames=2)
    g = np.asarray(music_beat_frames, dtype=np.float64).reshape(-1)
    g = g[(g >= -margin) & (g < p.shape[0] + margin)]
    return beat_lock(p, g, beat_detector=beat_detector) if g.size >= 2 else float("nan")


def phase_locking(events, grid, min_events: int = 4) -> float:
    """PLV of event positions (any unit) in a beat grid of the same unit: ``|mean exp(2πiφ)|``
    over the events inside the grid's span, ``φ`` each event's phase in its grid interval; NaN
    with fewer than ``min_events`` events inside. The core of :func:`beat_lock`."""
    g = np.asarray(grid, dtype=np.float64).reshape(-1)
    e = np.asarray(events, dtype=np.float64).reshape(-1)
    e = e[(e >= g[0]) & (e < g[-1])]
    if e.size < min_events:
        return float("nan")
    k = np.searchsorted(g, e, side="right") - 1
    phase = (e - g[k]) / (g[k + 1] - g[k])
    return float(np.abs(np.mean(np.exp(2j * np.pi * phase))))


def beat_f_measure(estimated, reference, window: float = 0.07) -> float:
    """Beat F-measure: one-to-one matches of estimated to reference beats within ``±window``
    (seconds, or whatever unit both are in), as mir_eval defines it; 0 when either is empty."""
    est = np.asarray(estimated, dtype=np.float64).reshape(-1)
    ref = np.asarray(reference, dtype=np.float64).reshape(-1)
    if est.size == 0 or ref.size == 0:
        return 0.0
    used = np.zeros(est.size, bool)
    hits = 0
    for r in ref:
        d = np.abs(est - r)
        d[used] = np.inf
        j = int(np.argmin(d))
        if d[j] <= window:
            used[j] = True
            hits += 1
    if hits == 0:
        return 0.0
    p, q = hits / est.size, hits / ref.size
    return 2 * p * q / (p + q)


# --------------------------------------------------------------------------------------------
# physical plausibility


def physical_foot_contact(joints, fps: float = FPS) -> float:
    """EDGE's physical foot contact score (PFC) of one clip, ``x 10^4`` included (lower is better).

    ``a_t``: pelvis acceleration from second differences (t = 1 .. T-2), its vertical (y) part
    clamped at >= 0, its norm normalised by the clip's maximum. Per side, the smaller horizontal
    (x, z) frame-to-frame displacement ``|p[t+1] - p[t]|`` (metres per frame) of ankle and toe
    (l: joints 7, 10; r: 8, 11). PFC = 10^4 · mean_t(min_l · min_r · a_t). A clip whose pelvis never
    accelerates scores 0. ``fps`` cancels in the normalisation; the foot displacements are per
    frame of the input, so compare figures at the same rate (EDGE: 30 fps).
    """
    fps = _check_fps(fps)
    p = _as_joints(joints, min_frames=3)
    dt = 1.0 / fps
    root = p[:, 0]
    root_a = (root[2:] - 2.0 * root[1:-1] + root[:-2]) / dt**2  # (T-2, 3)
    root_a[:, 1] = np.maximum(root_a[:, 1], 0.0)
    mag = np.linalg.norm(root_a, axis=-1)
    peak = mag.max()
    if peak <= 0.0:
        return 0.0
    mag = mag / peak
    l_ankle, r_ankle, l_toe, r_toe = FOOT_JOINTS
    feet = p[:, [l_ankle, l_toe, r_ankle, r_toe]][:, :, [0, 2]]
    foot_v = np.linalg.norm(feet[2:] - feet[1:-1], axis=-1)  # (T-2, 4)
    min_l = np.minimum(foot_v[:, 0], foot_v[:, 1])
    min_r = np.minimum(foot_v[:, 2], foot_v[:, 3])
    return float(np.mean(min_l * min_r * mag) * 1e4)


def foot_slide_pairs(joints, fps: float = FPS) -> tuple[np.ndarray, np.ndarray]:
    """The (foot joint, frame) pairs :func:`foot_sliding` averages: ``(slide, planted)``, both
    ``(T - 1, 4)`` over :data:`justlmd.lmd_dataset.core.skeleton.FOOT_JOINTS` (l/r ankle, l/r toe):
    the joint's horizontal (x, z) displacement from frame t to t + 1 in centimetres, and whether
    it is in contact at t by :func:`justlmd.lmd_dataset.core.motion.foot_contacts` (threshold 0.01 m
    per frame at 30 fps, i.e. 0.3 m/s, scaled to ``fps``)."""
    # Imported here: justlmd.lmd_dataset.core.motion pulls in torch, which the other metrics do not need.
    from .motion import CONTACT_THRESHOLD, foot_contacts

    fps = _check_fps(fps)
    p = _as_joints(joints, min_frames=2)
    planted = np.asarray(foot_contacts(p, threshold=CONTACT_THRESHOLD * FPS / fps))[:-1] > 0.5
    feet = p[:, list(FOOT_JOINTS)][:, :, [0, 2]]
    slide = np.linalg.norm(feet[1:] - feet[:-1], axis=-1) * 100.0  # (T-1, 4), cm per frame
    return slide, planted


def foot_sliding(joints, fps: float = FPS) -> float:
    """Mean horizontal (x, z) displacement, in centimetres, of a foot joint (ankles and toes,
    :data:`justlmd.lmd_dataset.core.skeleton.FOOT_JOINTS`) from frame t to t + 1 over the (joint, t) pairs
    where that joint is in contact at t by :func:`justlmd.lmd_dataset.core.motion.foot_contacts` — "cm per
    planted frame" (:func:`foot_slide_pairs`). The contact threshold (0.01 m per frame at 30 fps,
    i.e. 0.3 m/s) is scaled to ``fps``. 0.0 when no foot is ever planted."""
    slide, planted = foot_slide_pairs(joints, fps)
    if not planted.any():
        return 0.0
    return float(slide[planted].mean())


# --------------------------------------------------------------------------------------------
# a whole evaluation


def evaluate_motion_set(
    generated: Sequence,
    real: Sequence | None,
    music_beats: Sequence | None = None,
    fps: float = FPS,
    faithful: bool = False,
    bas_direction: str = "music",
    bas_beat_detector: str = "bailando",
) -> dict[str, float | None]:
    """All set metrics for one system.

    Args:
        generated: clips (T_i, 24, 3) of the system under test (metres, y-up, ``fps``).
        real: ground-truth clips for FID and for the normalisation of Div, or None.
        music_beats: per generated clip, its music beat frames at ``fps`` (or None for a clip
            without); None for no BAS.
        faithful: the reference's buggy kinetic acceleration and 1/120 s geometric velocities;
            the kinetic features stay at ``fps`` (not the reference's 1/60 s, see the module notes).
        bas_direction: "music" (Bailando, default) or "motion" (FACT's averaging).
        bas_beat_detector: the motion beats of BAS, "bailando" (default) or "fact" (see
            :func:`beat_align_score`).
    Returns:
        ``{"fid_k", "fid_g", "div_k", "div_g", "bas", "pfc"}`` as floats, None where the inputs do
        not allow a value: FID needs >= 2 clips in both sets, Div >= 2 generated clips and a real
        set (for its normalisation), BAS music beats; PFC is the mean over generated clips.
    """
    fps = _check_fps(fps)
    gen_list = list(generated)
    if not gen_list:
        raise MetricInputError("generated: no clips")
    real_list = list(real) if real is not None else []
    out: dict[str, float | None] = dict.fromkeys(METRIC_KEYS)
    for key, fn in (("k", kinetic_features), ("g", geometric_features)):
        gen_f = _feature_set(gen_list, "generated", fn, fps, faithful)
        if not real_list:
            continue
        real_f = _feature_set(real_list, "real", fn, fps, faithful)
        real_z, gen_z, _, _ = normalize_features(real_f, gen_f)
        if len(real_list) >= 2 and len(gen_list) >= 2:
            out[f"fid_{key}"] = frechet_distance(real_z, gen_z)
        if len(gen_list) >= 2:
            out[f"div_{key}"] = diversity(gen_z)
    if music_beats is not None:
        beats = list(music_beats)
        if len(beats) != len(gen_list):
            raise MetricInputError(
                f"music_beats has {len(beats)} entries for {len(gen_list)} generated clips"
            )
        scores = []
        for i, (j, b) in enumerate(zip(gen_list, beats)):
            if b is None:
                continue
            n_frames = np.asarray(j).shape[0]
            b = np.asarray(b).reshape(-1)
            if not ((b >= 0) & (b < n_frames)).any():
                continue  # no beat inside this clip: nothing to align
            try:
                scores.append(
                    beat_align_score(j, b, fps=fps, direction=bas_direction, beat_detector=bas_beat_detector)
                )
            except MetricInputError as exc:
                raise MetricInputError(f"generated[{i}]: {exc}") from None
        out["bas"] = float(np.mean(scores)) if scores else None
    pfc = []
    for i, j in enumerate(gen_list):
        try:
            pfc.append(physical_foot_contact(j, fps=fps))
        except MetricInputError as exc:
            raise MetricInputError(f"generated[{i}]: {exc}") from None
    out["pfc"] = float(np.mean(pfc))
    return out


_HEADERS = {
    "fid_k": "FID_k",
    "fid_g": "FID_g",
    "div_k": "Div_k",
    "div_g": "Div_g",
    "bas": "BAS",
    "pfc": "PFC",
    "gesture_accuracy": "Gesture acc.",
}


def _fmt(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool | np.bool_):
        return str(bool(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    v = float(value)
    if not math.isfinite(v):
        return str(v)
    if v == 0.0:
        return "0"
    decimals = max(0, 3 - int(math.floor(math.log10(abs(v)))))  # four significant digits
    return f"{v:.{decimals}f}"


def format_table(rows: Mapping[str, Mapping[str, object]]) -> str:
    """Markdown table, one row per system, columns the metrics in :data:`METRIC_KEYS` order then
    any other keys in first-seen order; ``–`` where a value is None or missing; numbers to four
    significant digits."""
    columns = [k for k in METRIC_KEYS if any(k in r for r in rows.values())]
    for r in rows.values():
        columns += [k for k in r if k not in columns]
    header = ["system"] + [_HEADERS.get(c, c) for c in columns]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * len(columns)) + "|"]
    for name, r in rows.items():
        cells = [str(name).replace("|", "\\|")] + [_fmt(r.get(c)) for c in columns]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------- lyric gestures


def _gesture_line_fields(line) -> tuple[str, float, float, str | None]:
    if isinstance(line, dict):
        text = str(line.get("text", ""))
        start, end = float(line["start"]), float(line["end"])
        g = line.get("gesture", keyword_of(text))
    else:
        text = str(getattr(line, "text", ""))
        start, end = float(line.start), float(line.end)
        g = getattr(line, "gesture", None) or keyword_of(text)
    return text, start, end, g


def lyric_gesture_hits(
    joints, lines: Sequence, fps: float = 30.0, t0: float = 0.0, keywords: Sequence[str] | None = None
) -> dict[str, tuple[int, int]]:
    """Per keyword, ``(hits, lines)``: of its lines within the motion, on how many the called-for
    gesture, and no other, is present (the counts behind :func:`lyric_gesture_accuracy`).

    Arguments as in :func:`lyric_gesture_accuracy`. Keywords with no line in the motion are left out.
    """
    allowed = set(KEYWORDS if keywords is None else keywords)
    unknown = allowed - set(KEYWORDS)
    if unknown:
        raise ValueError(f"unknown gesture keywords {sorted(unknown)}; expected some of {list(KEYWORDS)}")

    j = _check_joints(joints)
    scores = gesture_scores(j, fps)
    n = j.shape[0]
    counts: dict[str, list[int]] = {}
    for line in lines:
        _, start, end, g = _gesture_line_fields(line)
        if g is None or g not in allowed:
            continue
        lo = int(np.ceil((start - t0) * fps - 1e-6))
        hi = int(np.ceil((end - t0) * fps - 1e-6))
        lo, hi = max(lo, 0), min(hi, n)
        if hi - lo < max(3, int(0.25 * fps)):
            continue  # (almost) outside the motion
        pres = gesture_presence(j, lo, hi, fps, scores)
        present = {k for k, v in pres.items() if v >= PRESENCE}
        c = counts.setdefault(g, [0, 0])
        c[0] += int(present == {g})
        c[1] += 1
    return {k: (h, t) for k, (h, t) in counts.items()}


def lyric_gesture_accuracy(
    joints, lines: Sequence, fps: float = 30.0, t0: float = 0.0, keywords: Sequence[str] | None = None
) -> float | None:
    """Fraction of keyword lines during which the called-for gesture, and no other, is present.

    Args:
        joints: (T, 24, 3) joint positions, metres, y-up; frame ``f`` is at time ``t0 + f / fps``.
        lines: lyric lines (``LyricLine``/``SynthLine`` objects or dicts with ``text``, ``start``,
            ``end`` in seconds and optionally ``gesture``); a line's keyword is its ``gesture``
            field when given, else ``keyword_of(text)``.
        keywords: restrict to these keywords (default: all of :data:`KEYWORDS`).

    Returns the accuracy in [0, 1], or None when no line calls for a gesture within the motion.
    """
    counts = lyric_gesture_hits(joints, lines, fps, t0, keywords)
    total = sum(t for _, t in counts.values())
    return None if total == 0 else sum(h for h, _ in counts.values()) / total
