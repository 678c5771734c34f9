"""Scene pieces -> per-instance float32 arrays for the renderer's instanced draws (pure numpy).

Mesh instances (MESH_FLOATS per row): a xyz, b xyz, radius at a, radius at b, colour rgba.
Disc instances (DISC_FLOATS): centre xyz, radius in pixels, colour rgba, style (0 handle, 1 target ring);
a disc's centre pixel shows exactly its colour.
Shadow instances (SHADOW_FLOATS): a xz, b xz, height at a, height at b, radius, strength.
Line instances (LINE_FLOATS): p0 xyz, p1 xyz, colour at p0, colour at p1, width px, arc length
at p0 and p1 (metres), dash length (metres, 0 = solid).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from render.scene import RGBA, Figure, HandleState, Obstacle, Palette, Polyline, PoseLayer, TargetMarker

MESH_FLOATS = 12
DISC_FLOATS = 9
SHADOW_FLOATS = 8
LINE_FLOATS = 18


def _mesh_rows(a: np.ndarray, b: np.ndarray, ra: np.ndarray, rb: np.ndarray, colours: np.ndarray) -> np.ndarray:
    n = len(a)
    rows = np.empty((n, MESH_FLOATS), dtype=np.float32)
    rows[:, 0:3], rows[:, 3:6] = a, b
    rows[:, 6], rows[:, 7] = ra, rb
    rows[:, 8:12] = np.broadcast_to(colours, (n, 4))
    return rows


def _disc_rows(centres: np.ndarray, radii: np.ndarray, colours: np.ndarray, style: float) -> np.ndarray:
    n = len(centres)
    rows = np.empty((n, DISC_FLOATS), dtype=np.float32)
    rows[:, 0:3], rows[:, 3] = centres, radii
    rows[:, 4:8] = np.broadcast_to(colours, (n, 4))
    rows[:, 8] = style
    return rows


def bone_instances(joints: np.ndarray, parents: Sequence[int], figure: Figure, colour: RGBA) -> np.ndarray:
    """A tapered capsule for every bone of one pose (J, 3)."""
    j = np.asarray(joints, dtype=np.float64)
    child = np.array([c for c, p in enumerate(parents) if p >= 0], dtype=np.int64)
    par = np.asarray(parents, dtype=np.int64)[child]
    return _mesh_rows(j[par], j[child], figure.bone_radii[child, 0], figure.bone_radii[child, 1], np.asarray(colour))


def ball_instances(joints: np.ndarray, figure: Figure, colour: RGBA) -> np.ndarray:
    """A sphere at every joint the figure gives a radius (the head, the hands)."""
    j = np.asarray(joints, dtype=np.float64)
    ball = np.flatnonzero(figure.joint_radii > 0)
    r = figure.joint_radii[ball]
    return _mesh_rows(j[ball], j[ball], r, r, np.asarray(colour))


def figure_instances(joints: np.ndarray, parents: Sequence[int], figure: Figure, colour: RGBA) -> np.ndarray:
    """Bones and balls of one pose in one array."""
    return np.concatenate([bone_instances(joints, parents, figure, colour), ball_instances(joints, figure, colour)])


def layers_instances(layers: Iterable[PoseLayer], parents: Sequence[int], figure: Figure) -> np.ndarray:
    rows = [figure_instances(layer.joints, parents, figure, layer.colour) for layer in layers]
    return np.concatenate(rows) if rows else np.zeros((0, MESH_FLOATS), np.float32)


def handle_instances(joints: np.ndarray, states: np.ndarray, radius_px: float, palette: Palette) -> np.ndarray:
    """One handle disc per joint; hovered and selected handles are drawn a little larger."""
    j = np.asarray(joints, dtype=np.float64)
    s = np.asarray(states, dtype=np.int64)
    colours = np.array([palette.handle(HandleState(x)) for x in s]).reshape(-1, 4)
    scale = np.where((s == HandleState.HOVERED) | (s == HandleState.SELECTED), 1.3, 1.0)
    return _disc_rows(j, radius_px * scale, colours, 0.0)


def target_instances(targets: Sequence[TargetMarker], radius_px: float, palette: Palette) -> np.ndarray:
    """A ring marker at every target."""
    if not targets:
        return np.zeros((0, DISC_FLOATS), np.float32)
    p = np.array([t.position for t in targets], dtype=np.float64)
    return _disc_rows(p, np.full(len(p), radius_px), np.asarray(palette.target), 1.0)


def obstacle_instances(obstacles: Sequence[Obstacle], colour: RGBA) -> np.ndarray:
    if not obstacles:
        return np.zeros((0, MESH_FLOATS), np.float32)
    c = np.array([o.centre for o in obstacles], dtype=np.float64)
    h = np.array([o.height for o in obstacles], dtype=np.float64)
    r = np.array([o.radius for o in obstacles], dtype=np.float64)
    a = np.stack([c[:, 0], np.zeros(len(c)), c[:, 1]], axis=-1)
    b = np.stack([c[:, 0], h, c[:, 1]], axis=-1)
    return _mesh_rows(a, b, r, r, np.asarray(colour))


SHADOW_MAX_HEIGHT = 0.7  # bones entirely higher than this (metres) cast no contact shadow
SHADOW_SPREAD = 0.25     # a blob widens by this many metres per metre of height


def shadow_instances(joints: np.ndarray, parents: Sequence[int], figure: Figure, strength: float) -> np.ndarray:
    """Soft contact-shadow blobs under the low bones of a pose (J, 3), plus one broad blob under the root."""
    j = np.asarray(joints, dtype=np.float64)
    child = np.array([c for c, p in enumerate(parents) if p >= 0], dtype=np.int64)
    par = np.asarray(parents, dtype=np.int64)[child]
    low = np.minimum(j[par, 1], j[child, 1]) < SHADOW_MAX_HEIGHT
    child, par = child[low], par[low]
    rows = np.empty((len(child) + 1, SHADOW_FLOATS), dtype=np.float32)
    rows[:-1, 0:2], rows[:-1, 2:4] = j[par][:, [0, 2]], j[child][:, [0, 2]]
    rows[:-1, 4], rows[:-1, 5] = j[par][:, 1], j[child][:, 1]
    rows[:-1, 6] = figure.bone_radii[child].max(axis=1)
    rows[:-1, 7] = strength
    root = j[0]
    rows[-1] = (root[0], root[2], root[0], root[2], 0.0, 0.0, 0.28, 0.5 * strength)
    return rows


def obstacle_shadow_instances(obstacles: Sequence[Obstacle], strength: float) -> np.ndarray:
    rows = [(o.centre[0], o.centre[1], o.centre[0], o.centre[1], 0.0, 0.0, o.radius * 1.05, strength)
            for o in obstacles]
    return np.array(rows, dtype=np.float32).reshape(-1, SHADOW_FLOATS)


def line_instances(polylines: Iterable[Polyline]) -> np.ndarray:
    """Segments (and frame dots as zero-length segments) of all polylines."""
    rows = []
    for line in polylines:
        p = np.asarray(line.points, dtype=np.float64).reshape(-1, 3)
        if len(p) == 0:
            continue
        c = (np.asarray(line.colours, dtype=np.float64) if line.colours is not None
             else np.tile(np.asarray(line.colour), (len(p), 1)))
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        if len(p) > 1:
            seg = np.empty((len(p) - 1, LINE_FLOATS), dtype=np.float32)
            seg[:, 0:3], seg[:, 3:6] = p[:-1], p[1:]
            seg[:, 6:10], seg[:, 10:14] = c[:-1], c[1:]
            seg[:, 14], seg[:, 15], seg[:, 16], seg[:, 17] = line.width_px, s[:-1], s[1:], line.dash_m
            rows.append(seg)
        if line.dots_px > 0:
            dots = np.empty((len(p), LINE_FLOATS), dtype=np.float32)
            dots[:, 0:3], dots[:, 3:6], dots[:, 6:10], dots[:, 10:14] = p, p, c, c
            dots[:, 14], dots[:, 15], dots[:, 16], dots[:, 17] = line.dots_px, s, s, 0.0
            rows.append(dots)
    return np.concatenate(rows) if rows else np.zeros((0, LINE_FLOATS), np.float32)


def target_lines(joints: np.ndarray | None, targets: Sequence[TargetMarker], colour: RGBA) -> list[Polyline]:
    """A dashed line from each targeted joint to its target."""
    if joints is None:
        return []
    return [Polyline(np.stack([joints[t.joint], t.position]), colour, width_px=2.0, dash_m=0.04) for t in targets]


def screen_rect(points: np.ndarray, view_projection: np.ndarray, size: tuple[int, int], margin_m: float,
                margin_px: float = 4.0) -> tuple[int, int, int, int] | None:
    """The pixel rectangle (x, y, w, h), GL convention (origin bottom-left), that holds every point
    (N, 3) grown by `margin_m` metres at its depth plus `margin_px`; None if no point is given.
    Points at or behind the eye make the rectangle the whole viewport."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return None
    clip = np.concatenate([p, np.ones((len(p), 1))], axis=1) @ view_projection.T
    w = clip[:, 3]
    if (w <= 1e-3).any():
        return (0, 0, size[0], size[1])
    xy = (clip[:, :2] / w[:, None] * 0.5 + 0.5) * np.asarray(size, dtype=np.float64)
    grow = margin_m * view_projection[1, 1] * 0.5 * size[1] / w + margin_px  # metres -> pixels at depth w
    lo = np.floor((xy - grow[:, None]).min(axis=0))
    hi = np.ceil((xy + grow[:, None]).max(axis=0))
    x0, y0 = int(max(lo[0], 0)), int(max(lo[1], 0))
    x1, y1 = int(min(hi[0], size[0])), int(min(hi[1], size[1]))
    if x1 <= x0 or y1 <= y0:
        return (0, 0, 0, 0)
    return (x0, y0, x1 - x0, y1 - y0)


def cylinder_corners(obstacles: Sequence[Obstacle]) -> np.ndarray:
    """Points (8 N, 3) around the rims of the obstacles, for screen bounds."""
    ang = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
    pts = [np.stack([o.centre[0] + o.radius * np.cos(ang), np.full(8, y), o.centre[1] + o.radius * np.sin(ang)], -1)
           for o in obstacles for y in (0.0, o.height)]
    return np.concatenate(pts) if pts else np.zeros((0, 3))
