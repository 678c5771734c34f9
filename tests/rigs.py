"""Synthetic rigs for the take tests: one humanoid (tests.synth's bone lengths) under the naming of
a DCC tool or lab, with extra joints (fingers, a twist bone, a head-top end), and a motion on it.

`rig(style)` gives (names, parents, offsets in metres, t2m index of each joint or -1); `write_rig`
writes a take of it with `dno.motion.bvh_write.write_channels` and returns the true world
positions of the t2m joints, to compare the reader's view against.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dno.motion.bvh import forward_kinematics
from dno.motion.bvh_write import euler_degrees, write_channels
from dno.motion.skeleton import JOINT_NAMES, PARENTS
from tests import synth

_SIDED = ("hip", "knee", "ankle", "foot", "collar", "shoulder", "elbow", "wrist")
# style → (central names pelvis, spine1, spine2, spine3, neck, head; None drops a spine joint), sided pattern
STYLES: dict[str, tuple[tuple[str | None, ...], dict[str, str], tuple[str, str]]] = {
    "mixamo": (("mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2", "mixamorig:Neck",
                "mixamorig:Head"),
               dict(zip(_SIDED, ("UpLeg", "Leg", "Foot", "ToeBase", "Shoulder", "Arm", "ForeArm", "Hand"),
                        strict=True)), ("mixamorig:Left{p}", "mixamorig:Right{p}")),
    "vicon": (("Hips", "Ab", "Chest", None, "Neck", "Head"),
              dict(zip(_SIDED, ("Hip", "Knee", "Ankle", "Toes", "Collar", "Shoulder", "Elbow", "Wrist"), strict=True)),
              ("Left{p}", "Right{p}")),
    "smpl": (("Pelvis", "Spine1", "Spine2", "Spine3", "Neck", "Head"),
             dict(zip(_SIDED, ("Hip", "Knee", "Ankle", "Foot", "Collar", "Shoulder", "Elbow", "Wrist"), strict=True)),
             ("L_{p}", "R_{p}")),
    "iclone": (("CC_Base_Hip", "CC_Base_Waist", "CC_Base_Spine01", "CC_Base_Spine02", "CC_Base_NeckTwist01",
                "CC_Base_Head"),
               dict(zip(_SIDED, ("Thigh", "Calf", "Foot", "ToeBase", "Clavicle", "Upperarm", "Forearm", "Hand"),
                        strict=True)), ("CC_Base_L_{p}", "CC_Base_R_{p}")),
    "blender": (("pelvis", "spine", None, "chest", "neck", "head"),
                dict(zip(_SIDED, ("thigh", "shin", "foot", "toe", "shoulder", "upper_arm", "forearm", "hand"),
                         strict=True)), ("{p}.L", "{p}.R")),
    "biped": (("Bip01 Pelvis", "Bip01 Spine", "Bip01 Spine1", "Bip01 Spine2", "Bip01 Neck", "Bip01 Head"),
              dict(zip(_SIDED, ("Thigh", "Calf", "Foot", "Toe0", "Clavicle", "UpperArm", "Forearm", "Hand"),
                       strict=True)), ("Bip01 L {p}", "Bip01 R {p}")),
    "asf": (("root", "lowerback", "upperback", "thorax", "lowerneck", "head"),
            dict(zip(_SIDED, ("femur", "tibia", "foot", "toes", "clavicle", "humerus", "radius", "wrist"),
                     strict=True)),
            ("l{p}", "r{p}")),
}


def rig(style: str) -> tuple[list[str], list[int], np.ndarray, list[int]]:
    """names, parents, offsets (J, 3) metres, t2m joint of each joint (-1 for extras), file order."""
    central, sided, (left, right) = STYLES[style]
    base = synth.offsets()
    names, parents, offsets, t2m = [], [], [], []
    slot: dict[int, int] = {}  # t2m joint → its index in the rig
    dropped: set[int] = set()
    for t, name in enumerate(JOINT_NAMES):
        side, _, part = name.partition("_")
        if side in ("left", "right"):
            label = (left if side == "left" else right).format(p=sided[part])
        else:
            label = central[("pelvis", "spine1", "spine2", "spine3", "neck", "head").index(name)]
        if label is None:  # a dropped spine joint: its children hang from its parent
            dropped.add(t)
            continue
        parent, offset = PARENTS[t], base[t].copy()
        while parent in dropped:
            offset, parent = offset + base[parent], PARENTS[parent]
        slot[t] = len(names)
        names.append(label)
        parents.append(slot[parent] if parent >= 0 else -1)
        offsets.append(offset)
        t2m.append(t)
    for side, pattern in (("left", left), ("right", right)):  # extras: two finger joints and a twist bone
        sx = 1.0 if side == "left" else -1.0
        for k in range(2):
            parents.append(slot[JOINT_NAMES.index(f"{side}_wrist")] if k == 0 else len(names) - 1)
            names.append(pattern.format(p=f"Index{k + 1}"))
            offsets.append(np.array([0.04 * sx, 0.0, 0.01]))
            t2m.append(-1)
        names.append(pattern.format(p="ForeArmTwist"))
        parents.append(slot[JOINT_NAMES.index(f"{side}_elbow")])
        offsets.append(np.array([0.1 * sx, 0.0, 0.0]))
        t2m.append(-1)
    return names, parents, np.array(offsets), t2m


def motion(num_joints: int, frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Root positions (F, 3) metres and smooth local rotations (F, J, 3, 3)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 60.0
    freq, phase = rng.uniform(0.3, 1.5, (1, num_joints, 3)), rng.uniform(0, 2 * np.pi, (1, num_joints, 3))
    rotvec = 0.3 * np.sin(2 * np.pi * freq * t[:, None, None] + phase)
    rots = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(frames, num_joints, 3, 3)
    root = np.stack([0.2 * np.sin(t), 0.95 + 0.03 * np.sin(5 * t), 1.2 * t], axis=-1)
    return root, rots


def write_rig(path: Path, style: str, frames: int = 30, fps: float = 60.0, unit_per_m: float = 100.0,
              orders: list[str] | None = None, seed: int = 0, z_up: bool = False) -> np.ndarray:
    """Write a take of `rig(style)`; returns the true t2m joint positions (F, 22, 3) in metres (Y up).
    orders[j]: joint j's rotation channel order (default ZXY everywhere); z_up writes a Blender-style
    Z-up world (the root rotated +90° about X)."""
    names, parents, offsets, t2m = rig(style)
    root, rots = motion(len(names), frames, seed)
    truth_pos, _ = forward_kinematics(parents, _translations(offsets, root), rots)
    if z_up:
        turn = Rotation.from_euler("X", 90, degrees=True).as_matrix()
        rots[:, 0], root = turn @ rots[:, 0], root @ turn.T
    orders = orders or ["ZXY"] * len(names)
    channels = [tuple(f"{a}rotation" for a in orders[j]) for j in range(len(names))]
    channels[0] = ("Xposition", "Yposition", "Zposition") + channels[0]
    blocks = [euler_degrees(rots[:, j], orders[j]) for j in range(len(names))]
    blocks[0] = np.concatenate([root * unit_per_m, blocks[0]], axis=1)
    leaves = set(range(len(names))) - set(parents)
    write_channels(path, names, parents, offsets * unit_per_m, channels,
                   {j: offsets[j] * 0.5 * unit_per_m for j in leaves}, np.concatenate(blocks, axis=1), 1.0 / fps)
    index = [t2m.index(t) if t in t2m else -1 for t in range(len(JOINT_NAMES))]
    return np.stack([truth_pos[:, j] if j >= 0 else np.full((frames, 3), np.nan) for j in index], axis=1)


def _translations(offsets: np.ndarray, root: np.ndarray) -> np.ndarray:
    t = np.broadcast_to(offsets, (len(root),) + offsets.shape).copy()
    t[:, 0] = root
    return t
