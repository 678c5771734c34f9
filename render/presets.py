"""A mannequin-like figure for skeletons whose joints carry HumanML3D / SMPL names.

Keyed by joint name, so render/ stays independent of any particular skeleton module: the caller
passes its joint names (e.g. `dno.motion.skeleton.JOINT_NAMES`). Unknown names get a plain capsule.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from render.scene import Figure

# Radius (metres) at the parent end and at the joint end of the bone that ends at the named joint.
_BONE_RADII: dict[str, tuple[float, float]] = {
    "left_hip": (0.08, 0.076), "right_hip": (0.08, 0.076),
    "spine1": (0.095, 0.092), "spine2": (0.09, 0.098), "spine3": (0.095, 0.102),
    "left_knee": (0.07, 0.05), "right_knee": (0.07, 0.05),
    "left_ankle": (0.05, 0.038), "right_ankle": (0.05, 0.038),
    "left_foot": (0.036, 0.03), "right_foot": (0.036, 0.03),
    "neck": (0.05, 0.045), "head": (0.045, 0.05),
    "left_collar": (0.06, 0.055), "right_collar": (0.06, 0.055),
    "left_shoulder": (0.055, 0.05), "right_shoulder": (0.055, 0.05),
    "left_elbow": (0.048, 0.04), "right_elbow": (0.048, 0.04),
    "left_wrist": (0.04, 0.032), "right_wrist": (0.04, 0.032),
}
_JOINT_RADII: dict[str, float] = {"head": 0.098, "left_wrist": 0.042, "right_wrist": 0.042}
_DEFAULT_BONE = (0.035, 0.035)


_NESTING = 0.9  # a bone starts at most this share of the radius its parent bone ends with


def mannequin(joint_names: Sequence[str], parents: Sequence[int]) -> Figure:
    """A Figure for joints named like HumanML3D's 22 (others fall back to 3.5 cm capsules).

    At every joint the outgoing bones start thinner than the incoming bone ends, so the coarse
    capsule caps nest inside one ball instead of cutting through each other in a jagged seam.
    """
    bones = np.array([_BONE_RADII.get(n, _DEFAULT_BONE) for n in joint_names], dtype=np.float64).reshape(-1, 2)
    balls = np.array([_JOINT_RADII.get(n, 0.0) for n in joint_names], dtype=np.float64)
    for j, p in enumerate(parents):
        if p >= 0 and parents[p] >= 0:
            bones[j, 0] = min(bones[j, 0], _NESTING * bones[p, 1])
    for root in (j for j, p in enumerate(parents) if p < 0):
        # Bones leaving a root share their start: the thickest is the hub, the others nest in it.
        kids = sorted((c for c, q in enumerate(parents) if q == root), key=lambda c: -bones[c, 0])
        for c in kids[1:]:
            bones[c, 0] = min(bones[c, 0], _NESTING * bones[kids[0], 0])
    return Figure(bones, balls)
