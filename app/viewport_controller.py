"""Mouse handling in the 3D viewport: orbit / pan / zoom, pick and drag a joint on a camera-facing
plane, draw a root path on the ground, place and size obstacles.

`ViewportController.update(pointer, state)` runs once per UI frame with a `Pointer` (the mouse as
the viewport sees it, in viewport pixels). The window and the tests build the Pointer from ImGui's
state (`Pointer.from_imgui`); unit tests can also build it by hand. Edits go to the session, whose
worker streams the result back; nothing here waits for it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from imgui_bundle import imgui

from app.events import LEFT, MIDDLE, RIGHT
from app.state import AppState
from render import pick_joint, ray_camera_plane, ray_ground

PICK_RADIUS_PX = 12.0
CLICK_SLOP_PX = 3.0  # a press that moves less than this is a click
PATH_SPACING_M = 0.02
MIN_PATH_M = 0.1
DRAG_SEND_S = 1 / 30  # at most this often a new drag target: each one costs the DNO worker a retarget
MIN_OBSTACLE_M = 0.1
DEFAULT_OBSTACLE_M = 0.3
OBSTACLE_HEIGHT_M = 1.0
GROUND_REACH_M = 20.0  # an obstacle-tool press on ground farther than this from the view centre orbits


@dataclass(frozen=True)
class Pointer:
    """The mouse over the viewport this frame: (u, v) and (du, dv) in viewport pixels.

    pressed / down / released are per button (left, right, middle); hovered is False when another
    window covers the viewport at the cursor.
    """

    u: float
    v: float
    size: tuple[int, int]
    hovered: bool = True
    pressed: tuple[bool, bool, bool] = (False, False, False)
    down: tuple[bool, bool, bool] = (False, False, False)
    released: tuple[bool, bool, bool] = (False, False, False)
    du: float = 0.0
    dv: float = 0.0
    wheel: float = 0.0
    ctrl: bool = False
    shift: bool = False
    alt: bool = False
    dpr: float = 1.0  # framebuffer pixels per window unit (high-DPI), for pixel tolerances

    @staticmethod
    def from_imgui(origin: tuple[float, float], size: tuple[int, int], scale: tuple[float, float],
                   hovered: bool) -> Pointer:
        """The pointer of the viewport image drawn at `origin` (logical px) with `size` pixels."""
        io = imgui.get_io()
        mx, my = io.mouse_pos.x, io.mouse_pos.y
        valid = math.isfinite(mx) and abs(mx) < 1e7
        u = (mx - origin[0]) * scale[0] if valid else -1.0
        v = (my - origin[1]) * scale[1] if valid else -1.0
        d = io.mouse_delta if valid else imgui.ImVec2(0, 0)
        buttons = range(3)
        return Pointer(u, v, size, hovered and valid,
                       tuple(imgui.is_mouse_clicked(b) for b in buttons),
                       tuple(imgui.is_mouse_down(b) for b in buttons),
                       tuple(imgui.is_mouse_released(b) for b in buttons),
                       d.x * scale[0], d.y * scale[1], io.mouse_wheel if hovered else 0.0,
                       io.key_ctrl, io.key_shift, io.key_alt, float(scale[0]))


# ---- gestures: what a held button is doing --------------------------------------------------------

@dataclass
class Orbit:
    button: int
    travel: float = 0.0
    on_empty: bool = False


@dataclass
class Pan:
    button: int


@dataclass
class JointDrag:
    joint: int
    frame: int
    anchor: np.ndarray  # (3,) the joint where the drag started; the drag plane goes through it
    offset: np.ndarray  # (3,) joint minus the plane point under the cursor at the press
    last: tuple[float, float] | None = None  # where the last target was sent from
    sent_at: float = -1.0  # time.monotonic() of the last target
    travel: float = 0.0


@dataclass
class PathStroke:
    points: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class ObstacleGesture:
    centre: tuple[float, float]
    radius: float
    cid: str | None = None  # an existing obstacle being moved
    offset: tuple[float, float] = (0.0, 0.0)
    moved: bool = False
    keep_tool: bool = False  # Shift was held: the obstacle tool stays on for the next one


Gesture = Orbit | Pan | JointDrag | PathStroke | ObstacleGesture


class ViewportController:
    """Turns pointer frames into camera moves and session edits."""

    def __init__(self) -> None:
        self.gesture: Gesture | None = None

    def update(self, p: Pointer, state: AppState) -> None:
        if self.gesture is None:
            self._idle(p, state)
        else:
            self._continue(p, state)

    # --- no button held ---------------------------------------------------------------------

    def _idle(self, p: Pointer, state: AppState) -> None:
        pose = state.pose
        state.hovered = None
        if p.hovered and pose is not None and state.view.handles and state.tool == "drag":
            state.hovered = pick_joint(state.camera, p.size, pose, p.u, p.v, PICK_RADIUS_PX * p.dpr)
        if not p.hovered:
            return
        if p.wheel:
            state.camera = state.camera.zoom(0.88 ** p.wheel)
        if p.pressed[MIDDLE]:
            self.gesture = Pan(MIDDLE)
        elif p.pressed[RIGHT]:
            self.gesture = Orbit(RIGHT)
        elif p.pressed[LEFT]:
            self.gesture = self._press_left(p, state)

    def _press_left(self, p: Pointer, state: AppState) -> Gesture | None:
        if p.alt:
            return Orbit(LEFT)
        if state.tool == "obstacle":  # before Shift: Shift+click places one and keeps the tool
            return self._press_obstacle(p, state)
        if p.shift:
            return Pan(LEFT)
        if state.tool == "path":
            hit = _ground(state, p)
            return PathStroke([hit] if hit is not None else [])
        if state.hovered is not None and state.pose is not None:
            return self._press_joint(p, state, state.hovered)
        return Orbit(LEFT, on_empty=True)

    def _press_joint(self, p: Pointer, state: AppState, joint: int) -> JointDrag | None:
        state.selected = joint
        anchor = np.asarray(state.pose[joint], dtype=np.float64)
        hit = ray_camera_plane(state.camera, state.camera.pixel_ray(p.u, p.v, p.size), anchor)
        offset = anchor - hit if hit is not None else np.zeros(3)
        # grab now: the drags that follow are one gesture (one undo entry), and their first update comes sooner
        state.act("grab", state.session.grab, joint, state.frame, _hold(state, state.frame))
        return JointDrag(joint, state.frame, anchor, offset, last=(p.u, p.v))

    def _press_obstacle(self, p: Pointer, state: AppState) -> ObstacleGesture | Orbit:
        """On an obstacle: move it; on the ground: place one (drag to size it); above the horizon: orbit."""
        hit = _ground(state, p)
        target = state.camera.target
        if hit is None or math.dist(hit, (target[0], target[2])) > GROUND_REACH_M:
            return Orbit(LEFT, on_empty=True)
        for cid, centre, radius in obstacles(state):
            if math.dist(hit, centre) <= radius:
                return ObstacleGesture(centre, radius, cid, (centre[0] - hit[0], centre[1] - hit[1]))
        state.draft_obstacle = (hit, MIN_OBSTACLE_M)
        return ObstacleGesture(hit, MIN_OBSTACLE_M, keep_tool=p.shift)

    # --- a button held ------------------------------------------------------------------------

    def _continue(self, p: Pointer, state: AppState) -> None:
        g = self.gesture
        button = g.button if isinstance(g, (Orbit, Pan)) else LEFT
        if isinstance(g, Orbit):
            state.camera = state.camera.orbit_pixels(p.du / p.dpr, p.dv / p.dpr)
            g.travel += math.hypot(p.du, p.dv)
        elif isinstance(g, Pan):
            state.camera = state.camera.pan_pixels(p.du, p.dv, p.size)
        elif isinstance(g, JointDrag):
            self._drag_joint(p, state, g)
        elif isinstance(g, PathStroke):
            self._extend_path(p, state, g)
        elif isinstance(g, ObstacleGesture):
            self._size_obstacle(p, state, g)
        if p.released[button] or not p.down[button]:
            self._finish(state, g, p.dpr)
            self.gesture = None

    def _drag_joint(self, p: Pointer, state: AppState, g: JointDrag) -> None:
        g.travel += math.hypot(p.du, p.dv)
        if g.last is not None and math.dist(g.last, (p.u, p.v)) < 0.5 * p.dpr:
            return
        now = time.monotonic()
        if now - g.sent_at < DRAG_SEND_S and not p.released[LEFT]:
            return  # the release frame always sends, so the last target is where the mouse let go
        g.sent_at = now
        hit = ray_camera_plane(state.camera, state.camera.pixel_ray(p.u, p.v, p.size), g.anchor)
        if hit is None:
            return
        g.last = (p.u, p.v)
        target = tuple(float(x) for x in hit + g.offset)
        state.act("drag", state.session.drag, g.joint, g.frame, target, _hold(state, g.frame))

    def _extend_path(self, p: Pointer, state: AppState, g: PathStroke) -> None:
        hit = _ground(state, p)
        if hit is not None and (not g.points or math.dist(g.points[-1], hit) >= PATH_SPACING_M):
            g.points.append(hit)
            pts = np.asarray(g.points)
            state.draft_path = np.stack([pts[:, 0], np.full(len(pts), 0.012), pts[:, 1]], axis=-1)

    def _size_obstacle(self, p: Pointer, state: AppState, g: ObstacleGesture) -> None:
        hit = _ground(state, p)
        if hit is None:
            return
        if g.cid is None:
            g.radius = max(MIN_OBSTACLE_M, math.dist(hit, g.centre))
            g.moved = g.moved or math.dist(hit, g.centre) > MIN_OBSTACLE_M
            state.draft_obstacle = (g.centre, g.radius)
            return
        centre = (hit[0] + g.offset[0], hit[1] + g.offset[1])
        if math.dist(centre, g.centre) > 0.005:
            g.centre, g.moved = centre, True
            state.act("move obstacle", state.session.move_obstacle, g.cid, centre)

    def _finish(self, state: AppState, g: Gesture, dpr: float = 1.0) -> None:
        if isinstance(g, JointDrag) and g.last is not None:  # commit now: the pose shown is the final one
            state.act("release", state.session.release, g.joint, g.frame)
        elif isinstance(g, Orbit) and g.on_empty and g.travel < CLICK_SLOP_PX * dpr:
            state.selected = None
        elif isinstance(g, PathStroke):
            state.draft_path = None
            submit_path(state, g.points)
        elif isinstance(g, ObstacleGesture) and g.cid is None:
            state.draft_obstacle = None
            radius = g.radius if g.moved else DEFAULT_OBSTACLE_M
            state.act("add obstacle", state.session.add_obstacle, g.centre, radius)
            if not g.keep_tool:
                state.tool = "drag"  # one obstacle per click: a later drag is not another obstacle


# ---- helpers ------------------------------------------------------------------------------------

def _ground(state: AppState, p: Pointer) -> tuple[float, float] | None:
    hit = ray_ground(state.camera.pixel_ray(p.u, p.v, p.size))
    return None if hit is None else (float(hit[0]), float(hit[2]))


def obstacles(state: AppState) -> list[tuple[str, tuple[float, float], float]]:
    """(id, centre (x, z), radius) of the session's obstacle constraints."""
    cons = state.snap.constraints if state.snap is not None else ()
    return [(c.id, tuple(c.get("center")), float(c.get("radius"))) for c in cons if c.kind == "obstacle"]


def resample(points: np.ndarray, n: int) -> np.ndarray:
    """n points (n, 2) evenly spaced by arc length along a polyline (N, 2)."""
    pts = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])], axis=-1)


def submit_path(state: AppState, points: list[tuple[float, float]]) -> bool:
    """A drawn stroke -> a root path over the edit frames (the selected range or the whole motion)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 2 or np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() < MIN_PATH_M:
        state.messages.info("draw a longer stroke on the ground to set a root path")
        return False
    first, last = state.edit_frames()
    frames = list(range(first, last + 1))
    state.act("root path", state.session.set_root_path, frames, resample(pts, len(frames)).tolist())
    return not state.failed


def frame_character(state: AppState) -> None:
    """Aim the camera at the current pose and back off until it fits (the F key)."""
    if state.pose is not None:
        state.frame_pose(state.pose, room=1.0)


def _hold(state: AppState, frame: int) -> tuple[int, int] | None:
    """The selected range a drag at `frame` holds over, when 'hold over range' is on and covers it."""
    r = state.range
    return r if state.hold_range and r and r[0] <= frame <= r[1] else None
