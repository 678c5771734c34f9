"""What to draw in one frame: plain data, built by the app (or a script) from numpy arrays.

Nothing here touches GL. Colours are sRGB RGBA tuples in [0, 1]. Joint arrays are (J, 3) world
positions in metres, Y up; `parents[j]` is the parent joint of j (-1 for the root).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from render.camera import Camera

RGBA = tuple[float, float, float, float]


def hex_rgba(code: str, alpha: float = 1.0) -> RGBA:
    """'#rrggbb' -> an sRGB RGBA tuple."""
    code = code.lstrip("#")
    return (int(code[0:2], 16) / 255, int(code[2:4], 16) / 255, int(code[4:6], 16) / 255, alpha)


class HandleState(IntEnum):
    """How a joint handle is drawn; the app decides which joint is in which state."""

    NORMAL = 0
    HOVERED = 1
    SELECTED = 2
    PINNED = 3


@dataclass(frozen=True)
class Palette:
    body: RGBA = hex_rgba("#d8cfc4")
    handle_normal: RGBA = hex_rgba("#f4f6fa")
    handle_hovered: RGBA = hex_rgba("#ffd23f")
    handle_selected: RGBA = hex_rgba("#ff7a1a")
    handle_pinned: RGBA = hex_rgba("#e5334b")
    target: RGBA = hex_rgba("#33d17a")
    ghost: RGBA = hex_rgba("#dfe8f5", 0.3)
    onion_past: RGBA = hex_rgba("#6aa3ff", 0.5)
    onion_future: RGBA = hex_rgba("#ffa05c", 0.5)
    root_path: RGBA = hex_rgba("#f4f6fa", 0.9)
    target_path: RGBA = hex_rgba("#33d17a", 0.95)
    motion_path: RGBA = hex_rgba("#c58cff", 0.95)
    obstacle: RGBA = hex_rgba("#d9534f")
    sky_zenith: RGBA = hex_rgba("#1d2633")
    sky_horizon: RGBA = hex_rgba("#7d8a9c")
    ground: RGBA = hex_rgba("#4b5260")
    grid: RGBA = hex_rgba("#9aa3b2")
    axis_x: RGBA = hex_rgba("#e0524f")
    axis_z: RGBA = hex_rgba("#4f8ae0")

    def handle(self, state: HandleState) -> RGBA:
        return (self.handle_normal, self.handle_hovered, self.handle_selected, self.handle_pinned)[int(state)]


@dataclass(frozen=True)
class Figure:
    """The character's shape: tapered capsule radii per bone and extra spheres per joint.

    bone_radii (J, 2): radius at the parent end and at the joint end of the bone parent[j] -> j
    (row of the root unused). joint_radii (J,): a sphere at joint j if > 0 (e.g. the head).
    """

    bone_radii: np.ndarray
    joint_radii: np.ndarray

    @staticmethod
    def uniform(num_joints: int, radius: float = 0.035) -> Figure:
        return Figure(np.full((num_joints, 2), radius), np.zeros(num_joints))


@dataclass(frozen=True)
class PoseLayer:
    """A translucent extra pose (the ghost of the pre-edit motion, an onion skin): joints (J, 3)."""

    joints: np.ndarray
    colour: RGBA


@dataclass(frozen=True)
class TargetMarker:
    """Where a criterion wants `joint` to be: a marker at `position` (3,) and a line from the joint."""

    joint: int
    position: np.ndarray


@dataclass(frozen=True)
class Polyline:
    """A screen-space-width line through points (N, 3).

    colours (N, 4) overrides `colour` per point (for fading paths). dash_m > 0 draws dashes of that
    world length; dots_px > 0 puts a dot of that diameter on every point (frame ticks).
    """

    points: np.ndarray
    colour: RGBA = (1.0, 1.0, 1.0, 1.0)
    width_px: float = 3.0
    colours: np.ndarray | None = None
    dash_m: float = 0.0
    dots_px: float = 0.0


@dataclass(frozen=True)
class Obstacle:
    """A vertical cylinder standing on the ground at centre (x, z)."""

    centre: tuple[float, float]
    radius: float
    height: float = 1.0


@dataclass(frozen=True)
class Scene:
    """Everything one frame shows. All arrays are world-space metres; J = len(parents).

    handle_states (J,) of HandleState values draws a handle on every joint of `pose` (None: no
    handles), a disc of radius handle_px pixels. Handles and targets keep their colour when they
    are inside the body and are shown faded when something else is in front of them.
    """

    parents: tuple[int, ...]
    camera: Camera = field(default_factory=Camera)
    pose: np.ndarray | None = None
    figure: Figure | None = None
    ghost: PoseLayer | None = None
    onion_skins: tuple[PoseLayer, ...] = ()
    handle_states: np.ndarray | None = None
    handle_px: float = 6.5
    targets: tuple[TargetMarker, ...] = ()
    polylines: tuple[Polyline, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    palette: Palette = field(default_factory=Palette)
    show_ground: bool = True
    show_shadows: bool = True

    def __post_init__(self) -> None:
        j = len(self.parents)
        for name, joints in [("pose", self.pose), ("ghost", self.ghost and self.ghost.joints)] + [
                ("onion skin", layer.joints) for layer in self.onion_skins]:
            if joints is not None and np.shape(joints) != (j, 3):
                raise ValueError(f"{name} must be (J, 3) = ({j}, 3) to match parents, got {np.shape(joints)}")
        if self.handle_states is not None and np.shape(self.handle_states) != (j,):
            raise ValueError(f"handle_states must be ({j},), got {np.shape(self.handle_states)}")
        if self.handle_states is not None and self.pose is None:
            raise ValueError("handle_states needs a pose to put the handles on")

    @property
    def resolved_figure(self) -> Figure:
        return self.figure if self.figure is not None else Figure.uniform(len(self.parents))


# ---- scene-building helpers ---------------------------------------------------------------------

def root_trajectory(joints: np.ndarray, colour: RGBA = Palette.root_path, lift: float = 0.01,
                    root: int = 0) -> Polyline:
    """The root's path over all frames of joints (F, J, 3), projected onto the ground, dashed."""
    pts = np.asarray(joints, dtype=np.float64)[:, root].copy()
    pts[:, 1] = lift
    return Polyline(pts, colour, width_px=2.5, dash_m=0.08)


def target_path(points: np.ndarray, colour: RGBA = Palette.target_path, lift: float = 0.012) -> Polyline:
    """A drawn target path (N, 3) or (N, 2) of ground (x, z) points."""
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1] == 2:
        p = np.stack([p[:, 0], np.full(len(p), lift), p[:, 1]], axis=-1)
    return Polyline(p, colour, width_px=4.0)


def motion_path(joints: np.ndarray, joint: int, frames: range, current: int,
                colour: RGBA = Palette.motion_path) -> Polyline:
    """A Blender-style motion path of one joint over `frames` of joints (F, J, 3).

    Dots mark frames; the line fades away from the `current` frame in both directions.
    """
    idx = np.array([f for f in frames if 0 <= f < len(joints)])
    pts = np.asarray(joints, dtype=np.float64)[idx, joint]
    span = max(len(frames), 1)
    fade = 1.0 - 0.75 * np.abs(idx - current) / span
    colours = np.tile(np.asarray(colour), (len(idx), 1))
    colours[:, 3] *= fade
    return Polyline(pts, colour, width_px=2.0, colours=colours, dots_px=5.0)


def onion_skins(joints: np.ndarray, current: int, offsets: tuple[int, ...] = (-6, -4, -2, 2, 4, 6),
                palette: Palette | None = None) -> tuple[PoseLayer, ...]:
    """Past (blue) and future (orange) poses of joints (F, J, 3) around `current`, fading with distance."""
    palette = palette or Palette()
    layers = []
    reach = max(abs(o) for o in offsets) + 1
    for off in offsets:
        f = current + off
        if 0 <= f < len(joints) and off != 0:
            base = palette.onion_past if off < 0 else palette.onion_future
            alpha = base[3] * (1.0 - abs(off) / reach)
            layers.append(PoseLayer(np.asarray(joints[f], dtype=np.float64), base[:3] + (alpha,)))
    return tuple(layers)
