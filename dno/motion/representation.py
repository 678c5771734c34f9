"""The 263-dimensional HumanML3D motion features and back.

Layout of one frame (F, 263):
    [0]        root angular velocity about Y (rad / frame)
    [1:3]      root xz velocity in the root's heading frame (m / frame)
    [3]        root height (m)
    [4:67]     21 joints (1..21) relative to the root's xz, in its heading frame (m)
    [67:193]   21 local rotations of joints 1..21 as 6D (first two matrix columns)
    [193:259]  22 joint velocities in the heading frame (m / frame)
    [259:263]  foot contacts: left ankle, left foot, right ankle, right foot (0 / 1)
Frame t's velocities lead to frame t + 1; the last frame repeats the one before, so features and
joints have the same number of frames. `features_to_joints` uses only [0:67] (HumanML3D's
recover-from-ric path): frame 0 lands at the origin facing +Z.

The heading phi is `dno.motion.placement.heading` (smoothed over HEADING_SIGMA frames); R_y(phi) maps +Z
to forward. `canonicalize(j, floor=False, sigma=HEADING_SIGMA)` is the placement the features recover.
"""

from __future__ import annotations

import numpy as np
import torch

from dno.motion.placement import GROUND, ground_relative, heading, rotate_y
from dno.motion.skeleton import FOOT_JOINTS, MIRROR_PERM, NUM_JOINTS, ik

FEATURE_DIM = 263
SLICES = {
    "root_rot_vel": slice(0, 1), "root_lin_vel": slice(1, 3), "root_y": slice(3, 4),
    "ric": slice(4, 67), "rot": slice(67, 193), "local_vel": slice(193, 259), "contact": slice(259, FEATURE_DIM),
}
CONTACT_SPEED = 0.05  # m / frame (1 m/s): a foot slower than this and low counts as in contact
CONTACT_HEIGHT = 0.08  # m above the lowest point of the motion


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _next(a: np.ndarray) -> np.ndarray:
    """a[t + 1] - a[t], with the last difference repeated so the length stays F."""
    d = a[1:] - a[:-1]
    return np.concatenate([d, d[-1:]], axis=0) if len(d) else np.zeros_like(a)


def foot_contacts(joints: np.ndarray) -> np.ndarray:
    """(F, 4) contact flags for FOOT_JOINTS from speed and height."""
    feet = joints[:, list(FOOT_JOINTS)]
    speed = np.linalg.norm(_next(feet), axis=-1)
    low = feet[..., 1] < joints[..., 1].min() + CONTACT_HEIGHT
    return ((speed < CONTACT_SPEED) & low).astype(np.float32)


def joints_to_features(joints: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """joints (F, 22, 3) on the canonical skeleton `offsets` → features (F, 263) float32."""
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or len(joints) < 2:
        raise ValueError(f"joints must be (F>=2, {NUM_JOINTS}, 3), got {joints.shape}")
    joints = joints.astype(np.float64)
    phi = heading(joints)
    root = joints[:, 0]
    rot_vel = _wrap(_next(phi))
    lin_vel = rotate_y(_next(root), -phi)[:, [0, 2]]
    ric = rotate_y(ground_relative(joints), -phi[:, None])[:, 1:]
    local = ik(joints, offsets)[:, 1:]
    rot6d = np.concatenate([local[..., :, 0], local[..., :, 1]], axis=-1)
    vel = rotate_y(_next(joints), -phi[:, None])
    feats = np.concatenate([
        rot_vel[:, None], lin_vel, root[:, 1:2], ric.reshape(len(joints), -1),
        rot6d.reshape(len(joints), -1), vel.reshape(len(joints), -1), foot_contacts(joints),
    ], axis=-1)
    return feats.astype(np.float32)


def recover_root(features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """features (..., F, 263) → heading phi (..., F) and root position (..., F, 3); frame 0 at origin."""
    rot_vel = features[..., 0]
    phi = torch.cumsum(rot_vel, dim=-1) - rot_vel  # phi[t] = sum of velocities before t
    vel = features[..., 1:3]
    vel3 = torch.stack([vel[..., 0], torch.zeros_like(vel[..., 0]), vel[..., 1]], -1)
    step = rotate_y(vel3, phi)
    xz = torch.cumsum(step, dim=-2) - step
    root = torch.stack([xz[..., 0], features[..., 3], xz[..., 2]], -1)
    return phi, root


def features_to_joints(features: torch.Tensor) -> torch.Tensor:
    """Differentiable recover-from-ric: features (..., F, 263) → joints (..., F, 22, 3)."""
    if features.shape[-1] != FEATURE_DIM:
        raise ValueError(f"features must end in {FEATURE_DIM}, got {tuple(features.shape)}")
    phi, root = recover_root(features)
    ric = features[..., SLICES["ric"]].reshape(features.shape[:-1] + (NUM_JOINTS - 1, 3))
    ric = rotate_y(ric, phi[..., None])
    ric = ric + (root * root.new_tensor(GROUND))[..., None, :]
    return torch.cat([root[..., None, :], ric], dim=-2)


def features_to_joints_np(features: np.ndarray) -> np.ndarray:
    """numpy wrapper of features_to_joints: (..., F, 263) → (..., F, 22, 3) float32."""
    with torch.no_grad():
        out = features_to_joints(torch.as_tensor(np.asarray(features, dtype=np.float64)))
    return out.numpy().astype(np.float32)


def mirror_joints(joints: np.ndarray) -> np.ndarray:
    """Left/right mirror (x → −x, swap sides) of joints (..., 22, 3)."""
    out = joints[..., list(MIRROR_PERM), :].copy()
    out[..., 0] *= -1
    return out

