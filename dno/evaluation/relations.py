"""Müller-style boolean relations between joints, the geometric features of Bailando's FID_g.

Each relation holds or not at a frame (a hand above the neck, a knee bent, a foot fast); a window's
feature is the fraction of its frames in which each one holds. `dno.evaluation.metrics.geometric_features`
is the entry point (it checks shapes); joints are metres, Y up, on the t2m skeleton.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dno.motion.skeleton import FPS, MIRROR_PERM


@dataclass(frozen=True)
class Relation:
    """One boolean relation between joints, evaluated per frame.

    kind: "plane" p's signed distance from the plane (a, b, c), normal (b - a) × (c - a);
    "along" (p - c)·unit(b - a); "height" / "low" p's height above the frame's lowest joint
    above / below the threshold; "angle" the angle of (b - a) and (d - c) in (lo, hi) degrees;
    "vertical" the angle of (b - a) and +Y in (lo, hi); "speed" |v_p|; "move" p's velocity
    relative to a along unit(b - a); "nmove" p's velocity relative to a along the plane normal
    of (a, b, c). Lengths are in units of the window's body measures (`unit`: humerus "hl",
    shoulder width "sw", hip width "hw"), speeds in those units per second.
    """

    name: str
    kind: str
    joints: tuple[int, ...]
    threshold: float
    unit: str = "hl"
    upper: float = 180.0


# Thresholds follow Müller et al. / Bailando where their dance-oriented values suit everyday motion;
# the leg, torso and height ones are set so that each relation holds in some (~3-30 %) of the
# frames of real Bandai locomotion and gestures, since a relation that never holds measures nothing.
_LEFT_RELATIONS = (  # each also yields its mirror image on the right side
    Relation("left hand moves forward", "nmove", (12, 2, 1, 20), 1.8),
    Relation("left hand above neck", "along", (9, 12, 12, 20), 0.2),
    Relation("left hand moves up", "move", (3, 9, 20), 1.8),
    Relation("left elbow bent", "angle", (18, 16, 18, 20), 0.0, "deg", 110.0),
    Relation("left hand moves away from pelvis", "move", (0, 20, 20), 1.4),
    Relation("left hand fast", "speed", (20,), 2.5),
    Relation("left hand low", "low", (20,), 3.0),
    Relation("left upper arm raised", "angle", (12, 0, 16, 18), 25.0, "deg"),
    Relation("left foot in front", "plane", (0, 2, 11, 7), 0.38),
    Relation("left foot off floor", "height", (10,), 0.15),
    Relation("left foot raised high", "height", (7,), 0.6),
    Relation("left knee bent", "angle", (4, 1, 4, 7), 0.0, "deg", 130.0),
    Relation("left foot fast", "speed", (7,), 2.5),
    Relation("left thigh raised", "angle", (12, 0, 1, 4), 25.0, "deg"),
)
_CENTRAL_RELATIONS = (
    Relation("hands far apart", "along", (16, 17, 20, 21), 2.0, "sw"),
    Relation("hands move apart", "move", (20, 21, 21), 1.4),
    Relation("feet far apart", "along", (1, 2, 7, 8), 2.1, "hw"),
    Relation("pelvis ahead of feet and neck", "plane", (8, 7, 12, 0), 0.2),
    Relation("torso leaning", "vertical", (0, 12), 10.0, "deg"),
    Relation("pelvis fast", "speed", (0,), 2.3),
    Relation("crouching", "low", (0,), 3.3),
)


def _mirror(r: Relation) -> Relation:
    """The relation on the other side: joints swapped left/right; planes keep their orientation."""
    j = tuple(MIRROR_PERM[i] for i in r.joints)
    if r.kind in ("plane", "nmove"):
        j = (j[0], j[2], j[1]) + j[3:]
    return replace(r, name=r.name.replace("left", "right"), joints=j)


RELATIONS: tuple[Relation, ...] = tuple(
    x for r in _LEFT_RELATIONS for x in (r, _mirror(r))) + _CENTRAL_RELATIONS
GEOMETRIC_NAMES: tuple[str, ...] = tuple(r.name for r in RELATIONS)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip((_unit(u) * _unit(v)).sum(-1), -1.0, 1.0)))


def _evaluate(r: Relation, cur: np.ndarray, prev: np.ndarray, scale: float | np.ndarray, fps: float) -> np.ndarray:
    """Flags (N, T) of relation r on frames cur (N, T, 22, 3) with predecessors prev."""
    p = [cur[:, :, j] for j in r.joints]
    thr = r.threshold * scale
    if r.kind in ("angle", "vertical"):
        u = p[1] - p[0]
        v = p[3] - p[2] if r.kind == "angle" else np.array([0.0, 1.0, 0.0])
        angle = _angle_deg(u, v)
        return (angle > r.threshold) & (angle < r.upper)
    if r.kind in ("height", "low"):
        h = p[0][..., 1] - cur[..., 1].min(axis=-1)
        return h > thr if r.kind == "height" else h < thr
    if r.kind == "plane":
        return ((p[3] - p[0]) * _unit(np.cross(p[1] - p[0], p[2] - p[0]))).sum(-1) > thr
    if r.kind == "along":
        return ((p[3] - p[2]) * _unit(p[1] - p[0])).sum(-1) > thr
    if r.kind == "speed":
        return np.linalg.norm(p[0] - prev[:, :, r.joints[0]], axis=-1) * fps > thr
    if r.kind not in ("move", "nmove"):
        raise ValueError(f"unknown relation kind '{r.kind}'")
    a, mover = r.joints[0], r.joints[-1]
    v = ((cur[:, :, mover] - cur[:, :, a]) - (prev[:, :, mover] - prev[:, :, a])) * fps
    direction = p[1] - p[0] if r.kind == "move" else np.cross(p[1] - p[0], p[2] - p[0])
    return (v * _unit(direction)).sum(-1) > thr


def body_measures(x: np.ndarray) -> dict[str, np.ndarray]:
    """Median humerus length, shoulder width and hip width (N, 1) in metres of windows x (N, F, 22, 3)."""

    def med(i: int, j: int) -> np.ndarray:
        return np.median(np.linalg.norm(x[:, :, i] - x[:, :, j], axis=-1), axis=1)[:, None]

    return {"hl": np.maximum((med(16, 18) + med(17, 19)) / 2, 1e-3), "sw": np.maximum(med(16, 17), 1e-3),
            "hw": np.maximum(med(1, 2), 1e-3), "deg": np.ones((len(x), 1))}


def relation_fractions(x: np.ndarray, fps: float = FPS) -> np.ndarray:
    """(N, len(RELATIONS)): the fraction of frames 1..F-1 of windows x (N, F >= 2, 22, 3) float64 in
    which each relation holds (values in [0, 1])."""
    cur, prev = x[:, 1:], x[:, :-1]
    scale = body_measures(x)
    return np.stack([_evaluate(r, cur, prev, scale[r.unit], fps).mean(axis=1) for r in RELATIONS], axis=-1)
