"""The SMPL 24-joint skeleton in the canonical JustLMD world: y-up, metres, right-handed,
ground at y = 0. ``trans`` always means the world position of joint 0 (the pelvis)."""

from __future__ import annotations

import numpy as np

FPS = 30
#: Frames of one model window, training clip and metric segment: 5 s at 30 fps (EDGE).
WINDOW_FRAMES = 150
NUM_JOINTS = 24

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "l_hip", "r_hip", "spine1", "l_knee", "r_knee", "spine2", "l_ankle", "r_ankle",
    "spine3", "l_foot", "r_foot", "neck", "l_collar", "r_collar", "head", "l_shoulder",
    "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_hand", "r_hand",
)  # fmt: skip

PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)

# Offset of each joint from its parent in the rest pose (the mean SMPL body, as used by EDGE).
REST_OFFSETS = np.array(
    [
        [0.0, 0.0, 0.0],
        [0.05858135, -0.08228004, -0.01766408],
        [-0.06030973, -0.09051332, -0.01354254],
        [0.00443945, 0.12440352, -0.03838522],
        [0.04345142, -0.38646945, 0.008037],
        [-0.04325663, -0.38368791, -0.00484304],
        [0.00448844, 0.1379564, 0.02682033],
        [-0.01479032, -0.42687458, -0.037428],
        [0.01905555, -0.4200455, -0.03456167],
        [-0.00226458, 0.05603239, 0.00285505],
        [0.04105436, -0.06028581, 0.12204243],
        [-0.03483987, -0.06210566, 0.13032329],
        [-0.0133902, 0.21163553, -0.03346758],
        [0.07170245, 0.11399969, -0.01889817],
        [-0.08295366, 0.11247234, -0.02370739],
        [0.01011321, 0.08893734, 0.05040987],
        [0.12292141, 0.04520509, -0.019046],
        [-0.11322832, 0.04685326, -0.00847207],
        [0.2553319, -0.01564902, -0.02294649],
        [-0.26012748, -0.01436928, -0.03126873],
        [0.26570925, 0.01269811, -0.00737473],
        [-0.26910836, 0.00679372, -0.00602676],
        [0.08669055, -0.01063603, -0.01559429],
        [-0.0887537, -0.00865157, -0.01010708],
    ],
    dtype=np.float64,
)

# l_ankle, r_ankle, l_foot (toe), r_foot: the joints whose contacts make up the 4 contact channels.
FOOT_JOINTS: tuple[int, int, int, int] = (7, 8, 10, 11)
HEAD, PELVIS = 15, 0
L_WRIST, R_WRIST = 20, 21

# Where the SMPL neutral body's pelvis sits relative to the SMPL model origin in the rest pose
# (metres, body frame). EasyMocap's ``Th`` translates the model origin, not the pelvis, so the
# pelvis is at ``R(Rh) @ SMPL_PELVIS_REST + Th``. The exact value depends on the betas; without the
# licence-gated SMPL files we use the neutral template's value for every body.
SMPL_PELVIS_REST = np.array([-0.00179506, -0.22333345, 0.02821913], dtype=np.float64)

# Bones used by renderers and exporters: (parent, child) pairs.
BONES: tuple[tuple[int, int], ...] = tuple((p, c) for c, p in enumerate(PARENTS) if p >= 0)


def rest_joint_positions() -> np.ndarray:
    """Joint positions (24, 3) of the rest (zero) pose with the pelvis at the origin, metres."""
    pos = np.zeros((NUM_JOINTS, 3))
    for j in range(1, NUM_JOINTS):
        pos[j] = pos[PARENTS[j]] + REST_OFFSETS[j]
    return pos
