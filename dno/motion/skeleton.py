"""The 22-joint HumanML3D ("t2m") skeleton: names, parents, chains, forward and inverse kinematics.

Conventions: metres, Y up, 20 fps, a character faces +Z. Joint arrays are (..., 22, 3).
Rotations are 3x3 matrices (..., 22, 3, 3); `G[j]` is the global rotation of joint j and rotates
the rest offsets of j's children, so `p[c] = p[j] + G[j] @ offset[c]`.

`fk` takes numpy arrays or torch tensors (differentiable); `ik` is numpy.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FPS = 20
CM_PER_M = 100.0  # centimetres per metre: figures in cm are `metres * CM_PER_M`, back `cm / CM_PER_M`
MM_PER_M = 1000.0  # millimetres per metre, as CM_PER_M
JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
)
NUM_JOINTS = len(JOINT_NAMES)
PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
KINEMATIC_CHAINS: tuple[tuple[int, ...], ...] = (
    (0, 2, 5, 8, 11), (0, 1, 4, 7, 10), (0, 3, 6, 9, 12, 15), (9, 14, 17, 19, 21), (9, 13, 16, 18, 20),
)
FOOT_JOINTS_LEFT = (7, 10)
FOOT_JOINTS_RIGHT = (8, 11)
FOOT_JOINTS = (7, 10, 8, 11)
# Left/right swap used for mirroring (x -> -x).
MIRROR_PERM: tuple[int, ...] = (0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20)

# Rest directions of each bone (parent -> joint) in the rest pose (a T-pose facing +Z).
# Only single-child joints swing a bone from this direction, so its exact value does not matter
# for them; the children of the pelvis and of spine3 use the data-derived canonical offsets.
REST_DIRECTIONS = np.array([
    [0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, -1, 0],
    [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0],
    [1, 0, 0], [-1, 0, 0], [1, 0, 0], [-1, 0, 0], [1, 0, 0], [-1, 0, 0],
], dtype=np.float64)

# The "primary" child that defines a joint's swing; multi-child joints also use an across vector.
PRIMARY_CHILD = {0: 3, 1: 4, 2: 5, 3: 6, 4: 7, 5: 8, 6: 9, 7: 10, 8: 11, 9: 12, 12: 15, 13: 16,
                 14: 17, 16: 18, 17: 19, 18: 20, 19: 21}
# Joints whose rotation is a full frame: (primary child, (left child, right child)).
FRAME_JOINTS = {0: (3, (1, 2)), 9: (12, (13, 14))}

_ASSET = Path(__file__).resolve().parents[2] / "assets" / "skeleton.json"


def children(j: int) -> list[int]:
    return [c for c, p in enumerate(PARENTS) if p == j]


@dataclass(frozen=True)
class Skeleton:
    """Rest offsets (22, 3) in metres; offset[j] is joint j relative to its parent in the rest pose."""

    offsets: np.ndarray

    @property
    def bone_lengths(self) -> np.ndarray:
        return np.linalg.norm(self.offsets, axis=-1)

    def save(self, path: Path = _ASSET) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"joint_names": JOINT_NAMES, "parents": PARENTS,
                                    "offsets": np.round(self.offsets, 6).tolist()}, indent=1))

    @staticmethod
    def load(path: Path = _ASSET) -> Skeleton:
        if not path.exists():
            raise FileNotFoundError(f"{path} is missing; run `python -m dno.prior.data --build` to derive it")
        return Skeleton(np.asarray(json.loads(path.read_text())["offsets"], dtype=np.float64))


def _frame(primary: np.ndarray, across: np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) whose columns are x = across (orthogonalised), y = primary, z = x × y."""
    y = primary / np.linalg.norm(primary, axis=-1, keepdims=True)
    x = across - (across * y).sum(-1, keepdims=True) * y
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def derive_offsets(joints: np.ndarray) -> np.ndarray:
    """Canonical rest offsets (22, 3) from joint positions (N, 22, 3) of real motion.

    Bone lengths are medians over frames. The children of the pelvis and of spine3 keep their
    median direction in the parent's (primary, across) frame, so IK reproduces them exactly.
    """
    offsets = REST_DIRECTIONS.copy()
    bones = joints - joints[:, list((0,) + PARENTS[1:])]
    lengths = np.median(np.linalg.norm(bones, axis=-1), axis=0)
    for j, (prim, (left, right)) in FRAME_JOINTS.items():
        frame = _frame(joints[:, prim] - joints[:, j], joints[:, left] - joints[:, right])
        for c in children(j):
            local = np.einsum("nji,nj->ni", frame, bones[:, c])
            d = np.median(local, axis=0)
            offsets[c] = d / np.linalg.norm(d)
    offsets[1:] *= lengths[1:, None]
    offsets[0] = 0.0
    return offsets


def fk(rotations, root, offsets):
    """Forward kinematics, numpy or torch (differentiable) alike.

    rotations (..., 22, 3, 3) local, root (..., 3), offsets (22, 3) of the same array type
    → joints (..., 22, 3).
    """
    if isinstance(rotations, np.ndarray):
        einsum, stack = np.einsum, np.stack
    else:
        import torch

        einsum, stack = torch.einsum, torch.stack
    glob = [rotations[..., 0, :, :]]
    pos = [root]
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        pos.append(pos[p] + einsum("...ij,j->...i", glob[p], offsets[j]))
        glob.append(glob[p] @ rotations[..., j, :, :])
    return stack(pos, -2)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotation (..., 3, 3) taking unit vectors a onto b (Rodrigues)."""
    v = np.cross(a, b)
    c = (a * b).sum(-1)
    vx = np.zeros(v.shape + (3,))
    vx[..., 0, 1], vx[..., 0, 2], vx[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    vx = vx - np.swapaxes(vx, -1, -2)
    # Antiparallel vectors have no unique minimal rotation; 1 / (1 + c) is clamped to stay finite.
    k = 1.0 / np.maximum(1.0 + c, 1e-8)
    return np.eye(3) + vx + (vx @ vx) * k[..., None, None]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def ik(joints: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Inverse kinematics: joints (..., 22, 3) → local rotations (..., 22, 3, 3) on `offsets`.

    Each joint takes the minimal swing from its rest bone direction to the observed one (no
    twist is observable from positions); the pelvis and spine3 take a full frame from their
    primary child and the left-right across vector. Leaves get the identity.
    """
    shape = joints.shape[:-2]
    glob = np.zeros(shape + (NUM_JOINTS, 3, 3))
    local = np.zeros_like(glob)
    for j in range(NUM_JOINTS):
        parent_g = glob[..., PARENTS[j], :, :] if j > 0 else np.broadcast_to(np.eye(3), shape + (3, 3))
        if j in FRAME_JOINTS:
            prim, (left, right) = FRAME_JOINTS[j]
            observed = _frame(joints[..., prim, :] - joints[..., j, :], joints[..., left, :] - joints[..., right, :])
            rest = _frame(offsets[prim], offsets[left] - offsets[right])
            g = observed @ rest.T
        elif j in PRIMARY_CHILD:
            c = PRIMARY_CHILD[j]
            rest_dir = np.einsum("...ij,j->...i", parent_g, _unit(offsets[c]))
            g = _rotation_between(rest_dir, _unit(joints[..., c, :] - joints[..., j, :])) @ parent_g
        else:
            g = parent_g
        glob[..., j, :, :] = g
        local[..., j, :, :] = np.swapaxes(parent_g, -1, -2) @ g
    return local


def to_canonical(joints: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Retarget joints (..., 22, 3) onto the canonical skeleton's bone lengths: IK, then FK with `offsets`
    (the placement is kept; `dno.motion.placement.canonicalize` moves a motion)."""
    return fk(ik(joints, offsets), joints[..., 0, :], offsets)
