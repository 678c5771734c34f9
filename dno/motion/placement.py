"""Where a motion stands and which way it faces: heading, turning about +Y, the canonical placement.

Conventions of `dno.motion.skeleton`: metres, Y up, a character faces +Z. The heading phi of a
pose is the yaw of forward = up × across, across = (right hip - left hip) + (right shoulder - left
shoulder) (HumanML3D's definition); `rotate_y(v, phi)` maps +Z onto that forward. numpy, and torch
where noted.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from dno.motion.skeleton import NUM_JOINTS

HEADING_SIGMA = 2.0  # frames; HumanML3D smooths the forward direction before taking the heading
FACE_JOINTS = (1, 2, 16, 17)  # left hip, right hip, left shoulder, right shoulder
GROUND = (1.0, 0.0, 1.0)  # the x and z axes: a point's position over the floor


def rotate_y(v, phi):
    """Rotate vectors v (..., 3) about +Y by angle phi (...,); numpy or torch alike."""
    if isinstance(v, np.ndarray):
        cos, sin, stack = np.cos, np.sin, np.stack
    else:
        import torch

        cos, sin, stack = torch.cos, torch.sin, torch.stack
    c, s = cos(phi), sin(phi)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return stack([x * c + z * s, y, -x * s + z * c], -1)


def _forward(joints: np.ndarray) -> np.ndarray:
    """Unnormalised forward directions (F, 3) of joints (F, 22, 3): up × across."""
    l_hip, r_hip, l_shoulder, r_shoulder = (joints[:, j] for j in FACE_JOINTS)
    across = (r_hip - l_hip) + (r_shoulder - l_shoulder)
    return np.stack([across[:, 2], np.zeros(len(across)), -across[:, 0]], axis=-1)


def heading(joints: np.ndarray, sigma: float = HEADING_SIGMA) -> np.ndarray:
    """Heading yaw phi (F,) of joints (F, 22, 3), the forward direction smoothed over sigma frames (0: none)."""
    forward = _forward(joints)
    if sigma > 0 and len(forward) > 1:
        forward = gaussian_filter1d(forward, sigma, axis=0, mode="nearest")
    return np.arctan2(forward[:, 0], forward[:, 2])


def ground_relative(joints):
    """Joints (..., 22, 3) minus each pose's pelvis x and z (heights kept): the pose wherever the body
    stands. numpy (in the joints' dtype) or torch alike."""
    ground = np.array(GROUND, joints.dtype) if isinstance(joints, np.ndarray) else joints.new_tensor(GROUND)
    return joints - joints[..., :1, :] * ground


def canonicalize(joints: np.ndarray, *, floor: bool = True, sigma: float = 0.0) -> np.ndarray:
    """Joints (F, 22, 3) → the same motion (F, 22, 3), same dtype, in the canonical placement: frame 0's
    pelvis at the xz origin, frame 0 facing +Z (so the character's left is +X).

    floor: also put the lowest joint of all frames at y = 0. sigma: frames over which frame 0's facing
    is smoothed; 0 (a read file's placement) takes frame 0's own, HEADING_SIGMA the placement that
    `features_to_joints(joints_to_features(j))` recovers.
    """
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"canonicalize expects joints (F, {NUM_JOINTS}, 3), got {joints.shape}")
    out = joints.astype(np.float64)
    if floor:
        out[..., 1] -= out[..., 1].min()
    forward = _forward(joints[:1])[0]
    if sigma == 0 and np.hypot(forward[0], forward[2]) < 1e-8:
        raise ValueError("cannot find the facing direction: hips and shoulders are vertically aligned in frame 0")
    phi0 = heading(joints if sigma > 0 else joints[:1], sigma)[0]
    return rotate_y(out - out[0, 0] * np.array(GROUND), -phi0).astype(joints.dtype)
