"""A mannequin-like figure for skeletons whose joints carry HumanML3D / SMPL names.

Keyed by joint name, so render/ stays independent of any particular skeleton module: the caller
passes its joint names (e.g. `dno.skeleton.JOINT_NAMES`). Unknown names get a plain capsule.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from render.scene import Figure

# Radius (metres) at the parent end and at the joint end of the bone that ends at the named joint.
_BONE_RADII: dict[str, tuple[float, float]] = {
    "left_hip": (0.085, 0.075), "right_hip": (0.085, 0.075),
    "spine1": (0.095, 0.09), "spine2": (0.09, 0.095), "spine3": (0.095, 0.1),
    "left_knee": (0.07, 0.05), "right_knee": (0.07, 0.05),
    "left_ankle": (0.05, 0.038), "right_ankle": (0.05, 0.038),
    "left_foot": (0.036, 0.03), "right_foot": (0.036, 0.03),
    "neck": (0.05, 0.045), "head": (0.045, 0.05),
    "left_collar": (0.06, 0.055), "right_collar": (0.06, 0.055),
    "left_shoulder": (0.055, 0.05), "right_shoulder": (0.055, 0.05),
    "left_elbow": (0.048, 0.04), "right_elbow": (0.048, 0.04),
    "left_wrist": (0.04, 0.032), "right_wrist": (0.04, 0.032),
}
_JOINT_RADII: dict[str, float] = {"head": 0.105, "left_wrist": 0.042, "right_wrist": 0.042}
_DEFAULT_BONE = (0.035, 0.035)


def mannequin(joint_names: Sequence[str]) -> Figure:
    """A Figure for joints named like HumanML3D's 22 (others fall back to 3.5 cm capsules)."""
    bones = np.array([_BONE_RADII.get(n, _DEFAULT_BONE) for n in joint_names], dtype=np.float64)
    spheres = np.array([_JOINT_RADII.get(n, 0.0) for n in joint_names], dtype=np.float64)
    return Figure(bones.reshape(-1, 2), spheres)
