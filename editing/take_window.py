"""The pieces of a take document (editing.take_document): the shown motion of a take, one touched
window, and constraints moved between the take's frames and world and a window's."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from dno.motion.representation import joints_to_features
from dno.optim.windows import Placement
from editing.constraints import Constraint
from editing.document import Document


class TakeMotion:
    """A take's t2m motion: joints (F, 22, 3) float32 read-only (at 20 fps, or at the file's rate for the
    shown one), features (F, 263) computed when first asked for (a 10-minute take's are large and rarely
    wanted). Its duration is frames / the rate it is at (Session.rig.fps for the shown one)."""

    def __init__(self, joints: np.ndarray, offsets: np.ndarray):
        self.joints = np.asarray(joints, np.float32)
        self.joints.flags.writeable = False
        self._offsets = offsets

    @property
    def frames(self) -> int:
        return len(self.joints)

    def with_joints(self, joints: np.ndarray) -> TakeMotion:
        """The same take with other joints (F, 22, 3)."""
        return TakeMotion(joints, self._offsets)

    @cached_property
    def features(self) -> np.ndarray:
        return joints_to_features(self.joints, self._offsets)


@dataclass(eq=False)
class Window:
    """One touched window: frames [start, stop) of the take, its placement, its document, and the
    canonical joints (n, 22, 3) its fit decodes to (the zero of its change)."""

    index: int
    start: int
    stop: int
    weights: np.ndarray
    placement: Placement
    doc: Document | None = None
    fitted: np.ndarray | None = None
    index_seen: int = 0  # the window history's index at its last commit / restore

    def delta(self, joints: np.ndarray) -> np.ndarray:
        """The world change (n, 22, 3) of the window's canonical joints against its fit, unweighted."""
        return self.placement.vectors_to_world(np.asarray(joints, np.float64) - self.fitted)


def native_rows(native_source: np.ndarray, source: np.ndarray, ratio: float, joints: np.ndarray,
                rows: np.ndarray) -> np.ndarray:
    """The shown (native-rate) joints (len(rows), 22, 3) of native frames `rows`: native_source (N, 22, 3)
    there plus the change of the 20 fps joints (F20, 22, 3) against source (F20, 22, 3), linearly
    resampled (`ratio` native frames per 20 fps frame); a row no change reaches keeps its bits. Each row
    depends only on the two 20 fps frames around it, so rows recomputed for a part of the take are the
    values a whole-take pass gives."""
    i0, i1, w = grid_pairs(rows, ratio, len(source))
    w = w[:, None, None]
    step = (np.asarray(joints[i0], np.float64) - source[i0]) * (1 - w) + (np.asarray(joints[i1], np.float64)
                                                                           - source[i1]) * w
    out = np.array(native_source[rows])
    moved = np.abs(step).max(axis=(1, 2)) > 0
    out[moved] = (out[moved] + step[moved]).astype(out.dtype)
    return out


def grid_pairs(rows: np.ndarray, ratio: float, frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 20 fps frames i0 (len(rows),), i1 = i0 + 1 (both clamped to the take's `frames`) around native
    frames `rows` and the weight w of i1: the shown row is (1 - w)·[i0] + w·[i1] (`ratio` native frames
    per 20 fps frame)."""
    t = np.asarray(rows) / ratio
    i0 = np.clip(np.floor(t + 1e-9).astype(int), 0, frames - 1)
    i1 = np.minimum(i0 + 1, frames - 1)
    return i0, i1, np.clip(t - i0, 0.0, 1.0)


def move_constraint(c: Constraint, frame: Callable[[int], int], point: Callable, ground: Callable) -> Constraint:
    """`c` with its frames mapped by `frame` and its points (x, y, z) / ground points (x, z) mapped: a
    pin's points are resampled over its new frame range, a root path keeps one point per frame."""
    p = c.to_json()
    q = dict(p["params"])
    if "frame" in q:
        q["frame"] = frame(int(q["frame"]))
    if "hold" in q:
        q["hold"] = [frame(int(f)) for f in q["hold"]]
    if c.kind == "pin":
        points = np.asarray(q["points"], np.float64)
        count = q["hold"][1] - q["hold"][0] + 1
        q["points"] = points[np.round(np.linspace(0, len(points) - 1, count)).astype(int)]
    if "frames" in q:
        mapped = [frame(int(f)) for f in q["frames"]]
        keep = [i for i, f in enumerate(mapped) if f not in mapped[:i]]
        q["frames"] = [mapped[i] for i in keep]
        q["points"] = np.asarray(q["points"], np.float64)[keep]
    for key in ("to", "points", "pose"):
        if key in q and c.kind != "path":
            q[key] = np.round(point(np.asarray(q[key], np.float64)), 6).tolist()
    if c.kind == "path":
        q["points"] = np.round(ground(np.asarray(q["points"], np.float64)), 6).tolist()
    if c.kind == "obstacle":
        q["center"] = np.round(ground(np.asarray(q["center"], np.float64)), 6).tolist()
    return Constraint.from_json({**p, "params": q})
