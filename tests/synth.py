"""Synthetic motions for tests: smooth random rotations on a small skeleton through FK."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from dno.motion.skeleton import FRAME_JOINTS, NUM_JOINTS, REST_DIRECTIONS, fk, ik


def offsets() -> np.ndarray:
    """A plausible canonical skeleton (22, 3) in metres."""
    off = REST_DIRECTIONS * 0.2
    off[1], off[2], off[3] = [0.1, -0.08, 0.0], [-0.1, -0.08, 0.0], [0.0, 0.12, -0.02]
    off[4], off[5], off[7], off[8] = [0, -0.4, 0], [0, -0.4, 0], [0, -0.42, 0], [0, -0.42, 0]
    off[10], off[11] = [0, -0.05, 0.12], [0, -0.05, 0.12]
    off[12], off[13], off[14], off[15] = [0, 0.15, 0.02], [0.08, 0.1, 0], [-0.08, 0.1, 0], [0, 0.1, 0.03]
    assert set(FRAME_JOINTS) == {0, 9}
    return off


def motion(frames: int = 60, seed: int = 0, speed: float = 1.0) -> np.ndarray:
    """Joints (frames, 22, 3) of a smooth random motion travelling forward, feet near the floor."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 20.0
    freq = rng.uniform(0.5, 2.0, (1, NUM_JOINTS, 3))
    phase = rng.uniform(0, 2 * np.pi, (1, NUM_JOINTS, 3))
    rotvec = 0.25 * np.sin(2 * np.pi * freq * t[:, None, None] + phase)
    rotvec[:, 0] *= 0.3
    rots = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(frames, NUM_JOINTS, 3, 3)
    yaw = Rotation.from_euler("y", 0.3 * np.sin(t)).as_matrix()
    rots[:, 0] = yaw @ rots[:, 0]
    root = np.stack([0.1 * np.sin(t), 0.92 + 0.02 * np.sin(6 * t), speed * t], axis=-1)
    joints = fk(rots, root, offsets())
    joints[..., 1] -= joints[..., 1].min()
    return joints


def still(frames: int = 40, seed: int = 0) -> np.ndarray:
    """Joints (frames, 22, 3) float32: frame 0 of `motion(seed=seed)` held still."""
    return np.repeat(motion(1, seed)[:1], frames, axis=0).astype(np.float32)


def on_skeleton(frames: int, offsets: np.ndarray, seed: int = 0) -> np.ndarray:
    """Joints (frames, 22, 3) float32 exactly on `offsets` (22, 3): FK of the IK of `motion(frames, seed)`."""
    joints = motion(frames, seed)
    return fk(ik(joints, offsets), joints[:, 0], offsets).astype(np.float32)
