"""Fixed, synthetic scenes for the renderer's golden images, probes and benchmark.

The motion is built with numpy only: plausible HumanML3D rest offsets and a procedural walk cycle
through `dno.skeleton.fk` (numpy-only), so no data files or torch are needed.
"""

from __future__ import annotations

import math

import numpy as np

from dno import skeleton as sk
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
FIGURE = mannequin(sk.JOINT_NAMES)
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
    rot[:, 16] = _rz(np.full(frames, -1.25)) @ _ry(arm_swing * np.sin(w))  # arms down, swing opposite legs
    rot[:, 17] = _rz(np.full(frames, 1.25)) @ _ry(arm_swing * np.sin(w))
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
    return Camera(target=(0.0, height, 0.0), yaw=0.0, pitch=0.0, distance=distance)


def t_pose_scene() -> Scene:
    pose = t_pose()
    states = np.zeros(sk.NUM_JOINTS, dtype=np.int64)
    return Scene(sk.PARENTS, camera=Camera(target=(0.0, 0.9, 0.0), yaw=math.radians(25), pitch=math.radians(12),
                                           distance=3.4),
                 pose=pose, figure=FIGURE, handle_states=states)


def walk_scene(frame: int = 30, onion: int = 6) -> Scene:
    """A walking frame with the ghost of a stiffer walk, onion skins and the root trajectory."""
    motion = walk()
    ghost = walk(arm_swing=0.1, turn=0.0)
    offsets = tuple(o for o in (-6, -4, -2, 2, 4, 6)[:onion])
    pose = motion[frame]
    cam = Camera(target=(float(pose[0, 0]), 0.85, float(pose[0, 2])), yaw=math.radians(60),
                 pitch=math.radians(14), distance=4.2)
    return Scene(sk.PARENTS, camera=cam, pose=pose, figure=FIGURE,
                 ghost=PoseLayer(ghost[frame], Palette().ghost),
                 onion_skins=onion_skins(motion, frame, offsets),
                 polylines=(root_trajectory(motion),))


def handles_scene() -> Scene:
    """Every handle state, a target with its line, a drawn path, a motion path and an obstacle."""
    motion = walk()
    frame = 24
    pose = motion[frame]
    states = np.full(sk.NUM_JOINTS, int(HandleState.NORMAL))
    states[21] = HandleState.HOVERED   # right wrist
    states[20] = HandleState.SELECTED  # left wrist
    states[10] = HandleState.PINNED    # left foot
    states[0] = HandleState.PINNED
    target = pose[20] + np.array([0.1, 0.35, 0.25])
    path = np.stack([np.linspace(0.4, 1.6, 24), 0.6 * np.sin(np.linspace(0, 3, 24)) + 1.2], axis=-1)
    cam = Camera(target=(float(pose[0, 0]) + 0.3, 0.8, float(pose[0, 2]) + 0.3), yaw=math.radians(35),
                 pitch=math.radians(22), distance=4.5)
    return Scene(sk.PARENTS, camera=cam, pose=pose, figure=FIGURE, handle_states=states,
                 targets=(TargetMarker(20, target),),
                 polylines=(root_trajectory(motion), target_path(path),
                            motion_path(motion, 20, range(frame - 12, frame + 13), frame)),
                 obstacles=(Obstacle((1.3, 2.4), 0.3, 1.1),))


def full_scene(frame: int = 30) -> Scene:
    """The benchmark scene: character with handles, ghost, 6 onion skins, paths, a target, an obstacle."""
    base = walk_scene(frame)
    extra = handles_scene()
    return Scene(sk.PARENTS, camera=base.camera, pose=base.pose, figure=FIGURE, ghost=base.ghost,
                 onion_skins=base.onion_skins, handle_states=extra.handle_states,
                 targets=(TargetMarker(20, base.pose[20] + np.array([0.1, 0.3, 0.2])),),
                 polylines=extra.polylines, obstacles=extra.obstacles)
