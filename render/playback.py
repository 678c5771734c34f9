"""Scenes for looking at a motion: a good default camera, and one Scene per played frame.

Plain numpy; the caller passes skeleton facts (parents, figure, which joints are the hips) as data.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from render.camera import Camera
from render.scene import Figure, Scene, onion_skins, root_trajectory


def facing_yaw(pose: np.ndarray, left_hip: int, right_hip: int) -> float:
    """The yaw (radians, 0 = facing +Z) a pose (J, 3) faces: (left hip - right hip) x up."""
    across = pose[left_hip] - pose[right_hip]
    forward = np.array([-across[2], 0.0, across[0]])  # across x (0, 1, 0)
    if np.linalg.norm(forward) < 1e-9:
        return 0.0
    return math.atan2(forward[0], forward[2])


def portrait_camera(pose: np.ndarray, yaw: float, turn_deg: float = 50.0, pitch_deg: float = 12.0,
                    margin: float = 1.5) -> Camera:
    """A three-quarter view of a pose (J, 3) facing `yaw`: the eye `turn_deg` off the front, the
    target at the pose's middle, far enough back for the whole body with room around it."""
    lo, hi = pose.min(axis=0), pose.max(axis=0)
    lo[1] = min(lo[1], 0.0)  # keep the floor contact in view
    centre = (lo + hi) / 2.0
    base = Camera(yaw=yaw + math.radians(turn_deg), pitch=math.radians(pitch_deg))
    extent = max(float(hi[1] - lo[1]), float(np.linalg.norm((hi - lo)[[0, 2]])), 1.0)
    distance = margin * 0.5 * extent / math.tan(base.fov_y / 2.0)
    return replace(base, target=(float(centre[0]), float(centre[1]), float(centre[2])), distance=distance)


@dataclass(frozen=True)
class PlaybackStyle:
    """What a playback frame shows besides the pose."""

    onion: tuple[int, ...] = ()       # frame offsets of onion skins, e.g. (-6, -3, 3, 6)
    trajectory: bool = True           # the root's ground path over the whole motion
    follow: bool = True               # the camera target tracks the root
    follow_smoothing: float = 0.85    # share of the old target kept each frame (video)


DEFAULT_STYLE = PlaybackStyle()


def motion_scene(joints: np.ndarray, frame: int, parents: tuple[int, ...], figure: Figure | None,
                 camera: Camera, style: PlaybackStyle = DEFAULT_STYLE) -> Scene:
    """The Scene of frame `frame` of joints (F, J, 3)."""
    if joints.ndim != 3 or joints.shape[1:] != (len(parents), 3):
        raise ValueError(f"joints must be (F, {len(parents)}, 3), got {joints.shape}")
    if not 0 <= frame < len(joints):
        raise ValueError(f"frame {frame} is outside the motion's 0..{len(joints) - 1}")
    lines = (root_trajectory(joints),) if style.trajectory and len(joints) > 1 else ()
    layers = onion_skins(joints, frame, style.onion) if style.onion else ()
    return Scene(parents, camera=camera, pose=np.asarray(joints[frame], dtype=np.float64), figure=figure,
                 onion_skins=layers, polylines=lines)


def playback_scenes(joints: np.ndarray, frames: range, parents: tuple[int, ...], figure: Figure | None,
                    camera: Camera, style: PlaybackStyle = DEFAULT_STYLE) -> Iterator[Scene]:
    """Yield the Scene of each frame in `frames`, the camera following the root if style.follow."""
    cam = camera
    for i, f in enumerate(frames):
        if style.follow and i > 0:
            root = joints[f, 0]
            cam = cam.follow(np.array([root[0], cam.target[1], root[2]]), smoothing=style.follow_smoothing)
        yield motion_scene(joints, f, parents, figure, cam, style)
