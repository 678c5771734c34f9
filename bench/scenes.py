"""Fixed, synthetic scenes: what bench.render times, and the renderer tests' golden images and probes.

The motion is built with numpy only: plausible HumanML3D rest offsets and a procedural walk cycle
through `dno.motion.skeleton.fk` (numpy-only), so no data files or torch are needed.
"""

from __future__ import annotations

import math

import numpy as np

from dno.motion import skeleton as sk
from render import (
    Camera,
    HandleState,
    Obstacle,
    PoseLayer,
    Scene,
    TargetMarker,
    mannequin,
    motion_path,
    onion_skins,
    root_trajectory,
    target_path,
)
from render.scene import Palette

# Rest offsets (22, 3) in metres, parent -> joint, T-pose facing +Z (left is +X).
OFFSETS = np.array([
    [0.0, 0.0, 0.0], [0.06, -0.085, -0.01], [-0.06, -0.085, -0.01], [0.0, 0.11, -0.02],
    [0.0, -0.39, 0.0], [0.0, -0.39, 0.0], [0.0, 0.135, 0.015], [0.0, -0.4, -0.035],
    [0.0, -0.4, -0.035], [0.0, 0.055, 0.005], [0.0, -0.055, 0.12], [0.0, -0.055, 0.12],
    [0.0, 0.21, -0.02], [0.08, 0.12, -0.015], [-0.08, 0.12, -0.015], [0.0, 0.09, 0.045],
    [0.11, 0.04, -0.01], [-0.11, 0.04, -0.01], [0.26, 0.0, 0.0], [-0.26, 0.0, 0.0],
    [0.25, 0.0, 0.0], [-0.25, 0.0, 0.0],
])
STANDING_HEIGHT = 0.93
FIGURE = mannequin(sk.JOINT_NAMES, sk.PARENTS)
WRIST = sk.JOINT_NAMES.index("right_wrist")  # the dragged joint of the scenes
FPS = sk.FPS


def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def t_pose() -> np.ndarray:
    """(22, 3) T-pose standing on the ground at the origin."""
    rot = np.broadcast_to(np.eye(3), (sk.NUM_JOINTS, 3, 3))
    return sk.fk(rot, np.array([0.0, STANDING_HEIGHT, 0.0]), OFFSETS)


def walk(frames: int = 60, speed: float = 1.3, turn: float = 0.35, arm_swing: float = 0.45,
         phase: float = 0.0) -> np.ndarray:
    """A procedural walk (F, 22, 3) at 20 fps along a gentle left curve, starting at the origin."""
    t = np.arange(frames) / FPS
    w = 2.0 * math.pi * 0.95 * t + phase  # ~0.95 strides per second per leg
    heading = turn * t  # radians, turning left
    rot = np.broadcast_to(np.eye(3), (frames, sk.NUM_JOINTS, 3, 3)).copy()
    swing = 0.42 * np.sin(w)
    rot[:, 0] = _ry(heading) @ _rx(np.full(frames, 0.06))  # slight forward lean
    rot[:, 1] = _rx(-swing - 0.05)  # left thigh: negative angle swings forward
    rot[:, 2] = _rx(swing - 0.05)
    rot[:, 4] = _rx(0.35 + 0.45 * np.maximum(0.0, np.sin(w + 1.9)))  # knees bend on the swing
    rot[:, 5] = _rx(0.35 + 0.45 * np.maximum(0.0, np.sin(w + 1.9 + math.pi)))
    rot[:, 7] = _rx(-0.25 + 0.2 * np.sin(w))
    rot[:, 8] = _rx(-0.25 - 0.2 * np.sin(w))
    rot[:, 16] = _rz(np.full(frames, -1.38)) @ _ry(arm_swing * np.sin(w))  # arms down, swing opposite legs
    rot[:, 17] = _rz(np.full(frames, 1.38)) @ _ry(arm_swing * np.sin(w))
    rot[:, 18] = _ry(np.full(frames, -0.35))  # elbows slightly bent forward
    rot[:, 19] = _ry(np.full(frames, 0.35))
    rot[:, 12] = _rx(np.full(frames, -0.08))
    step = speed / FPS
    root = np.zeros((frames, 3))
    root[:, 0] = np.cumsum(np.sin(heading)) * step
    root[:, 2] = np.cumsum(np.cos(heading)) * step
    root[:, 1] = STANDING_HEIGHT - 0.035 + 0.025 * np.cos(2 * w)
    joints = sk.fk(rot, root, OFFSETS)
    joints[..., 1] -= joints[..., 1].min() - 0.02  # keep the lowest foot on the floor
    return joints


def front_camera(height: float = 0.9, distance: float = 3.2) -> Camera:
    """Straight in front of the character at the origin, level: joints project predictably."""
    return Camera(target=(0.0, height, 0.0), yaw=0.0, pitch=0.0, distance=distance)


def _states() -> np.ndarray:
    states = np.full(sk.NUM_JOINTS, int(HandleState.NORMAL))
    for name, state in (("right_elbow", HandleState.HOVERED), ("right_wrist", HandleState.SELECTED),
                        ("right_foot", HandleState.PINNED), ("pelvis", HandleState.PINNED)):
        states[sk.JOINT_NAMES.index(name)] = state
    return states


def _around(pose: np.ndarray, yaw_deg: float, pitch_deg: float, distance: float, height: float = 0.8) -> Camera:
    return Camera(target=(float(pose[0, 0]), height, float(pose[0, 2])), yaw=math.radians(yaw_deg),
                  pitch=math.radians(pitch_deg), distance=distance)


def _detour() -> np.ndarray:
    """A drawn target path (N, 2) on the ground: from frame 24's root, swinging right, then ahead."""
    s = np.linspace(0.0, 1.0, 32)
    return np.stack([0.34 - 0.9 * np.sin(np.pi * s) * 0.6 + 0.1 * s, 1.58 + 2.0 * s], axis=-1)


OBSTACLE = Obstacle((1.7, 2.35), 0.25, 1.0)


def t_pose_scene() -> Scene:
    states = np.zeros(sk.NUM_JOINTS, dtype=np.int64)
    return Scene(sk.PARENTS, camera=Camera(target=(0.0, 0.9, 0.0), yaw=math.radians(25), pitch=math.radians(12),
                                           distance=3.4),
                 pose=t_pose(), figure=FIGURE, handle_states=states)


def walk_scene(frame: int = 30, onion: int = 6) -> Scene:
    """A walking frame with the ghost of a stiffer walk, onion skins and the root trajectory."""
    motion = walk()
    ghost = walk(arm_swing=0.1, turn=0.0)
    offsets = (-6, -4, -2, 2, 4, 6)[:onion]
    pose = motion[frame]
    return Scene(sk.PARENTS, camera=_around(pose, -62, 14, 4.4), pose=pose, figure=FIGURE,
                 ghost=PoseLayer(ghost[frame], Palette().ghost),
                 onion_skins=onion_skins(motion, frame, offsets),
                 polylines=(root_trajectory(motion),))


def handles_scene() -> Scene:
    """Every handle state, a target with its line, a drawn path, a motion path and an obstacle."""
    motion = walk()
    frame = 24
    pose = motion[frame]
    target = pose[WRIST] + np.array([-0.1, 0.45, 0.2])
    return Scene(sk.PARENTS, camera=_around(pose, -38, 18, 3.6, height=0.85), pose=pose, figure=FIGURE,
                 handle_states=_states(), targets=(TargetMarker(WRIST, target),),
                 polylines=(root_trajectory(motion), target_path(_detour()),
                            motion_path(motion, WRIST, range(frame - 12, frame + 13), frame)),
                 obstacles=(OBSTACLE,))


def full_scene(frame: int = 30) -> Scene:
    """The benchmark scene: character with handles, ghost, 6 onion skins, paths, a target, an obstacle."""
    motion = walk()
    base = walk_scene(frame)
    pose = base.pose
    return Scene(sk.PARENTS, camera=base.camera, pose=pose, figure=FIGURE, ghost=base.ghost,
                 onion_skins=base.onion_skins, handle_states=_states(),
                 targets=(TargetMarker(WRIST, pose[WRIST] + np.array([-0.1, 0.45, 0.2])),),
                 polylines=(root_trajectory(motion), target_path(_detour()),
                            motion_path(motion, WRIST, range(frame - 12, frame + 13), frame)),
                 obstacles=(OBSTACLE,))
