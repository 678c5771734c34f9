"""The render.Scene of the current UI frame, built from the app state and the session's snapshot."""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np

from app.state import AppState
from app.viewport_controller import OBSTACLE_HEIGHT_M, obstacles
from render import Figure, HandleState, Obstacle, Palette, Polyline, PoseLayer, Scene, TargetMarker, mannequin
from render.scene import motion_path, onion_skins, root_trajectory, target_path

PALETTE = Palette()
MOTION_PATH_REACH = 30  # frames either side of the playhead
MOTION_PATH_JOINTS = ("left_wrist", "right_wrist")  # traced besides the selected joint


@lru_cache(maxsize=4)
def figure(rig) -> Figure:
    """The mannequin of an `editing.rig.Rig` (built once per rig)."""
    return mannequin(rig.joint_names, rig.parents)


def _covers(c, frame: int) -> bool:
    hold = c.get("hold")
    return c.enabled and hold[0] <= frame <= hold[1]


def handle_states(state: AppState, frame: int) -> np.ndarray:
    """(J,) HandleState per joint: pinned, then selected, then hovered win over normal."""
    states = np.full(len(state.rig.parents), int(HandleState.NORMAL), dtype=np.int32)
    for c in state.snap.constraints if state.snap is not None else ():
        if c.kind == "pin" and _covers(c, frame):
            states[c.get("joint")] = int(HandleState.PINNED)
    if state.hovered is not None:
        states[state.hovered] = int(HandleState.HOVERED)
    if state.selected is not None:
        states[state.selected] = int(HandleState.SELECTED)
    return states


def targets(state: AppState, frame: int) -> tuple[TargetMarker, ...]:
    """Markers where enabled drag constraints want their joint at this frame."""
    cons = state.snap.constraints if state.snap is not None else ()
    return tuple(TargetMarker(c.get("joint"), np.asarray(c.get("to"), dtype=np.float64))
                 for c in cons if c.kind == "drag" and _covers(c, frame))


def lines(state: AppState, joints: np.ndarray, frame: int) -> tuple:
    out = []
    if state.view.trajectory and len(joints) > 1:
        out.append(root_trajectory(joints))
    for c in state.snap.constraints if state.snap is not None else ():
        if c.kind == "path" and c.enabled:
            out.append(target_path(np.asarray(c.get("points"), dtype=np.float64)))
    if state.view.motion_paths and len(joints) > 1:
        span = range(max(0, frame - MOTION_PATH_REACH), min(len(joints), frame + MOTION_PATH_REACH + 1))
        traced = {state.rig.index(name) for name in MOTION_PATH_JOINTS}
        if state.selected is not None:
            traced.add(state.selected)
        for j in sorted(traced):
            out.append(motion_path(joints, j, span, frame))
    if state.draft_path is not None and len(state.draft_path) > 1:
        out.append(target_path(state.draft_path, colour=PALETTE.handle_hovered))
    return tuple(out)


def scene_obstacles(state: AppState) -> tuple[Obstacle, ...]:
    obs = [Obstacle(centre, radius, OBSTACLE_HEIGHT_M) for _, centre, radius in obstacles(state)]
    if state.draft_obstacle is not None:
        centre, radius = state.draft_obstacle
        obs.append(Obstacle(centre, radius, OBSTACLE_HEIGHT_M))
    return tuple(obs)


def _scaled(lines: tuple[Polyline, ...], k: float) -> tuple[Polyline, ...]:
    if k == 1.0:
        return lines
    return tuple(replace(p, width_px=p.width_px * k, dots_px=p.dots_px * k) for p in lines)


def build_scene(state: AppState, px_scale: float = 1.0) -> Scene:
    """Everything the viewport shows this frame (the ground alone before there is a motion).

    px_scale: render pixels per window unit (the render / shown size ratio times the high-DPI
    framebuffer scale); pixel sizes (handles, lines) scale by it, so they look the same on screen."""
    joints = state.joints
    if joints is None:
        return Scene((), camera=state.camera, obstacles=scene_obstacles(state))
    frame = state.frame
    pose = joints[frame].astype(np.float64)
    ghost = None
    if state.view.ghost and state.ghost is not None and len(state.ghost) == len(joints):
        before = state.ghost[frame].astype(np.float64)
        if np.abs(before - pose).max() > 1e-3:
            ghost = PoseLayer(before, PALETTE.ghost)
    onion = ()
    if state.view.onion:
        k, step = state.view.onion_count, state.view.onion_step
        onion = onion_skins(joints, frame, tuple(o * step for o in range(-k, k + 1) if o != 0), PALETTE)
    rig = state.rig
    return Scene(rig.parents, camera=state.camera, pose=pose, figure=figure(rig), ghost=ghost, onion_skins=onion,
                 handle_states=handle_states(state, frame) if state.view.handles else None,
                 handle_px=6.5 * px_scale, targets=targets(state, frame),
                 polylines=_scaled(lines(state, joints, frame), px_scale),
                 obstacles=scene_obstacles(state), palette=PALETTE)
