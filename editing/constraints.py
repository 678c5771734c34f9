"""Constraints: what the user has asked of the motion, as plain parameters that build DNO criteria.

A `Constraint` is an immutable record (id, kind, JSON-able params, enabled). Its criterion is a
pure function of the params and the motion length, so a constraint saves as its params and
compares by value. Ids name the handle a constraint belongs to: dragging the same joint at the
same frame again changes the constraint "drag:right_wrist@40" instead of adding another one, which
is also how a stream of drag updates coalesces into one DNO run.

Kinds and params (frames are 0-based, positions metres, Y up):
    drag      joint (int), frame, to (x, y, z), hold (first, last): the joint at `to` over hold
    pin       joint, hold (first, last), points ((x, y, z) per held frame): keep where it was
    path      frames (K,), points ((x, z) per frame): the pelvis on the ground
    obstacle  center (x, z), radius: a circle on the ground the pelvis keeps out of
    keyframe  frame, pose ((x, y, z) x 22): the whole pose at a frame
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from dno.motion.skeleton import JOINT_NAMES, NUM_JOINTS
from dno.optim.criteria import Criterion, JointTarget, KeyframePose, Obstacles, RootPath
from editing.motion import EditError

KINDS = ("drag", "pin", "path", "obstacle", "keyframe")
OBSTACLE_WEIGHT = 10.0  # obstacle penetration (m²) counts ten times a squared position error
OBSTACLE_REACH = 0.5  # m: frames whose pelvis is this close to an obstacle may change


def _freeze(value: Any) -> Any:
    """Lists and arrays → nested tuples of plain floats / ints, so params compare and hash by value."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _finite(name: str, value: Any) -> None:
    a = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise EditError(f"{name} must be finite numbers, got {value!r}")


MAX_WEIGHT = 100.0


def check_weight(weight: float) -> float:
    """A constraint weight: a finite number in (0, MAX_WEIGHT]."""
    if isinstance(weight, bool) or not isinstance(weight, (int, float, np.integer, np.floating)) \
            or not 0 < float(weight) <= MAX_WEIGHT:
        raise EditError(f"a constraint weight must be a number in (0, {MAX_WEIGHT:g}], got {weight!r}; "
                        f"to switch a constraint off, disable it instead")
    return float(weight)


def check_frame(frame: int, frames: int | None, what: str = "frame") -> int:
    """A frame index checked against a motion of `frames` frames (None: only >= 0)."""
    if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)):
        raise EditError(f"{what} must be an integer frame index, got {frame!r}")
    frame = int(frame)
    if frame < 0 or (frames is not None and frame >= frames):
        limit = f"0..{frames - 1}" if frames is not None else ">= 0"
        raise EditError(f"{what} {frame} is outside the motion ({limit}); pick a frame inside it")
    return frame


@dataclass(frozen=True)
class Constraint:
    """One active constraint. params are JSON-able nested tuples (see the module docstring)."""

    id: str
    kind: str
    params: tuple[tuple[str, Any], ...]
    enabled: bool = True
    weight: float = 1.0  # scales the criterion against the other constraints and content preservation

    def __post_init__(self):
        if self.kind not in KINDS:
            raise EditError(f"unknown constraint kind {self.kind!r}; known: {', '.join(KINDS)}")
        check_weight(self.weight)

    def get(self, key: str) -> Any:
        return dict(self.params)[key]

    @property
    def label(self) -> str:
        p = dict(self.params)
        if self.kind in ("drag", "pin"):
            return f"{self.kind} {JOINT_NAMES[p['joint']]} @ {p.get('frame', p['hold'][0])}"
        if self.kind == "path":
            return f"root path ({len(p['frames'])} points)"
        if self.kind == "obstacle":
            return f"obstacle at ({p['center'][0]:.2f}, {p['center'][1]:.2f}) r {p['radius']:.2f}"
        return f"keyframe @ {p['frame']}"

    def with_enabled(self, enabled: bool) -> Constraint:
        return replace(self, enabled=enabled)

    def with_weight(self, weight: float) -> Constraint:
        return replace(self, weight=check_weight(weight))

    def last_frame(self) -> int:
        """The largest frame index the constraint refers to (-1: none)."""
        p = dict(self.params)
        if self.kind in ("drag", "pin"):
            return int(p["hold"][1])
        if self.kind == "path":
            return int(max(p["frames"]))
        return int(p["frame"]) if self.kind == "keyframe" else -1

    def criterion(self, frames: int) -> Criterion:
        """The DNO criterion of this constraint on a motion of `frames` frames, times its weight."""
        return self.terms(frames)[0]

    def terms(self, frames: int) -> tuple[Criterion, Criterion]:
        """(criterion times the weight, stop criterion in plain m²) on a motion of `frames` frames, built once."""
        crit = self._criterion(frames)
        weighted = replace(crit, weight=crit.weight * self.weight) if self.weight != 1.0 else crit
        return weighted, (replace(crit, weight=1.0) if crit.weight != 1.0 else crit)

    def _criterion(self, frames: int) -> Criterion:
        if self.last_frame() >= frames:
            raise EditError(f"{self.label} refers to frame {self.last_frame()} but the motion has {frames} "
                            f"frames; remove the constraint or pick a frame inside the motion")
        p = dict(self.params)
        if self.kind == "drag":
            first, last = p["hold"]
            return JointTarget.at(frames, [(f, p["joint"], p["to"]) for f in range(first, last + 1)])
        if self.kind == "pin":
            first, last = p["hold"]
            return JointTarget.at(frames, [(f, p["joint"], pt) for f, pt in zip(range(first, last + 1), p["points"],
                                                                                strict=True)])
        if self.kind == "path":
            return RootPath(np.array(p["frames"]), np.array(p["points"], np.float32))
        if self.kind == "obstacle":
            return Obstacles(np.array([p["center"]]), np.array([p["radius"]]), weight=OBSTACLE_WEIGHT)
        return KeyframePose(np.array([p["frame"]]), np.array([p["pose"]], np.float32))

    def stop_criterion(self, frames: int) -> Criterion:
        """What `EditConfig.tol_cm` is checked against: the criterion in plain m² (weight 1)."""
        return self.terms(frames)[1]

    def edited_frames(self, joints: np.ndarray) -> list[int]:
        """Frames of the current motion joints (F, 22, 3) that this constraint may change."""
        p = dict(self.params)
        if self.kind in ("drag", "pin"):
            return list(range(p["hold"][0], p["hold"][1] + 1))
        if self.kind == "path":
            return [int(f) for f in p["frames"]]
        if self.kind == "keyframe":
            return [int(p["frame"])]
        dist = np.linalg.norm(joints[:, 0, [0, 2]] - np.asarray(p["center"]), axis=-1)
        return np.flatnonzero(dist < p["radius"] + OBSTACLE_REACH).tolist()

    def to_json(self) -> dict:
        return {"id": self.id, "kind": self.kind, "params": dict(self.params), "enabled": self.enabled,
                "weight": self.weight}

    @staticmethod
    def from_json(d: dict) -> Constraint:
        try:
            params = tuple(sorted((str(k), _freeze(v)) for k, v in dict(d["params"]).items()))
            return Constraint(str(d["id"]), str(d["kind"]), params, bool(d.get("enabled", True)),
                              float(d.get("weight", 1.0)))
        except (KeyError, TypeError, AttributeError, ValueError) as e:
            raise EditError(f"malformed constraint record {json.dumps(d)[:200]}: {e}") from e


def _make(cid: str, kind: str, **params: Any) -> Constraint:
    return Constraint(cid, kind, tuple(sorted((k, _freeze(v)) for k, v in params.items())))


def drag(joint: int, frame: int, to: tuple[float, float, float], hold: tuple[int, int] | None = None) -> Constraint:
    """The joint (index) at `to` at `frame`, or over every frame of `hold` = (first, last)."""
    _finite("drag target", to)
    if len(to) != 3:
        raise EditError(f"a drag target is a point (x, y, z) in metres, got {to!r}")
    first, last = hold if hold is not None else (frame, frame)
    if not first <= frame <= last:
        raise EditError(f"hold {hold} must contain the dragged frame {frame}")
    return _make(drag_id(joint, frame), "drag", joint=joint, frame=frame, to=to, hold=(first, last))


def drag_id(joint: int, frame: int) -> str:
    """The id of the drag of joint (index) at frame: drags of it again change that constraint."""
    return f"drag:{JOINT_NAMES[joint]}@{frame}"


def pin(joint: int, hold: tuple[int, int], joints: np.ndarray) -> Constraint:
    """Keep the joint where it is in joints (F, 22, 3) over the frames hold = (first, last)."""
    first, last = hold
    points = np.asarray(joints[first : last + 1, joint], np.float64).round(6)
    return _make(f"pin:{JOINT_NAMES[joint]}@{first}-{last}", "pin", joint=joint, hold=(first, last), points=points)


def root_path(frames: list[int], points: list[tuple[float, float]]) -> Constraint:
    """The pelvis at ground points (x, z), one per frame."""
    pts = np.asarray(points, np.float64)
    if pts.ndim != 2 or pts.shape != (len(frames), 2) or len(frames) == 0:
        raise EditError(f"a root path needs one (x, z) point per frame: {len(frames)} frames, points {pts.shape}")
    if len(set(frames)) != len(frames):
        raise EditError("a root path lists each frame at most once")
    _finite("root path points", pts)
    return _make("path", "path", frames=[int(f) for f in frames], points=pts)


def obstacle(number: int, center: tuple[float, float], radius: float) -> Constraint:
    """Obstacle `number`: a circle of `radius` m around center (x, z)."""
    _finite("obstacle", (*center, radius))
    if len(center) != 2 or not radius > 0:
        raise EditError(f"an obstacle needs a ground center (x, z) and a radius > 0, got {center!r}, {radius!r}")
    return _make(f"obstacle:{number}", "obstacle", center=center, radius=float(radius))


def keyframe(frame: int, pose: np.ndarray) -> Constraint:
    """The whole pose (22, 3) metres at `frame`."""
    pose = np.asarray(pose, np.float64)
    if pose.shape != (NUM_JOINTS, 3):
        raise EditError(f"a keyframe pose is (22, 3) joint positions in metres, got {pose.shape}")
    _finite("keyframe pose", pose)
    return _make(f"key@{frame}", "keyframe", frame=frame, pose=pose.round(6))


def find(current: tuple[Constraint, ...], cid: str) -> Constraint:
    """The constraint `cid` of `current`; an EditError that lists the ids otherwise."""
    for c in current:
        if c.id == cid:
            return c
    names = ", ".join(c.id for c in current) or "none"
    raise EditError(f"no constraint {cid!r}; the active ones are: {names}")
