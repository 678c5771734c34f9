"""A take's native frames against the prior's 20 fps grid (editing.take_document), and its constraints
moved between the take (native frames, world) and a window (20 fps frames, its placement).

The take shows native frame f as its source there plus the windows' change linearly resampled from the
two 20 fps frames around it (take_window.native_rows): (1 - a)·d[i0] + a·d[i1]. So a joint is met at
native frame f when both of those grid frames hold the change it needs there: a drag (and a pin, per
held frame) at f goes to a window held over i0 and i1, its target shifted by what the source's own
curve between the grid frames does at f (`shift`); the window then puts the joint at that shifted
target on both, and the resample passes through the user's target at f. A pin's grid points are the
source plus the change its held native frames ask for, interpolated to each grid frame's time (exact
where the ratio is whole: 120, 60, 100 fps). The native frames and hold ride along in the window's
constraint (NATIVE) so the take shows, saves and undoes it at the file's frame numbers (a drag the
window moves onto the limb's reach is rebuilt there without them: it shows at the native frame nearest
its grid frame). Keyframes and root paths go to the nearest grid frame. A drag between grid frames has
two frames of point rows (6): a second one in a window passes dno.optim.rows.MAX_EDIT_ROWS with the
anchors, so that run takes DNO steps (its kinematic commit meets the target all the same).
"""

from __future__ import annotations

import numpy as np

from dno.motion import reach
from dno.optim.criteria import CONTENT_MARGIN
from editing.constraints import Constraint
from editing.drags import held_by
from editing.motion import EditConfig
from editing.take_window import TakeMotion, grid_pairs, move_constraint

NATIVE = "native"  # a window constraint's param: [frame, hold first, hold last] in the take's frames (drags, pins)


class NativeGrid:
    """Native frames ↔ 20 fps frames of one take: native_source (N, 22, 3) and source (F20, 22, 3), its
    t2m joints at the file's rate and at 20 fps, `ratio` native frames per 20 fps frame."""

    def __init__(self, native_source: np.ndarray, source: np.ndarray, ratio: float):
        self.native_source, self.source, self.ratio = native_source, source, ratio
        self.frames, self.native_frames = len(source), len(native_source)

    def to20(self, frame: int) -> int:
        """The 20 fps frame nearest native frame `frame`."""
        return min(int(round(frame / self.ratio)), self.frames - 1)

    def to_native(self, frame: int) -> int:
        """The native frame nearest 20 fps frame `frame`."""
        return min(int(round(frame * self.ratio)), self.native_frames - 1)

    def span(self, first: int, last: int) -> tuple[int, int]:
        """The 20 fps frames (first, last) whose resample makes native frames first..last: the grid frame at
        or before `first` and the one at or after `last` (one frame where `last` lies on the grid)."""
        i0, _, _ = grid_pairs(np.array([first]), self.ratio, self.frames)
        j0, j1, w = grid_pairs(np.array([last]), self.ratio, self.frames)
        return int(i0[0]), int(j1[0] if w[0] > 1e-9 else j0[0])

    def shift(self, frames, joint: int) -> np.ndarray:
        """(len(frames), 3) joint `joint`'s native source at native `frames` minus the resample of the 20 fps
        source there: what a change held equal on the two grid frames around each leaves of the native curve."""
        frames = np.asarray(frames)
        i0, i1, w = grid_pairs(frames, self.ratio, self.frames)
        lerp = self.source[i0, joint] * (1.0 - w[:, None]) + self.source[i1, joint] * w[:, None]
        return np.asarray(self.native_source[frames, joint], np.float64) - lerp

    def edited20(self, c: Constraint, shown: np.ndarray) -> list[int]:
        """The 20 fps frames constraint c (native frames) reaches, given the shown joints (N, 22, 3)."""
        frames = c.edited_frames(shown)
        if c.kind in ("drag", "pin"):
            lo, hi = self.span(min(frames), max(frames))
            return list(range(lo, hi + 1))
        return sorted({self.to20(f) for f in frames})

    def to_window(self, c: Constraint, start: int, placement) -> Constraint:
        """c in native frames and world coordinates → the window's (from 20 fps frame `start`, `placement`)."""
        if c.kind not in ("drag", "pin"):
            return move_constraint(c, lambda f: self.to20(f) - start, placement.to_local, placement.ground_to_local)
        p = c.to_json()
        q = dict(p["params"])
        joint, (first, last) = int(q["joint"]), (int(f) for f in q["hold"])
        lo, hi = self.span(first, last)
        q["hold"] = [lo - start, hi - start]
        if c.kind == "drag":
            frame = int(q["frame"])
            q["frame"] = min(max(self.to20(frame), lo), hi) - start
            q["to"] = np.asarray(q["to"], np.float64) - self.shift([frame], joint)[0]
        else:  # a pin: each grid frame the source plus the change the held native frames need at its time
            frame = first
            change = np.asarray(q["points"], np.float64) - self.native_source[first:last + 1, joint]
            times = np.arange(lo, hi + 1) * self.ratio
            at = np.stack([np.interp(times, np.arange(first, last + 1), change[:, k]) for k in range(3)], -1)
            q["points"] = self.source[lo:hi + 1, joint] + at
        for key in ("to", "points"):
            if key in q:
                q[key] = np.round(placement.to_local(np.asarray(q[key], np.float64)), 6).tolist()
        q[NATIVE] = [frame, first, last]
        return Constraint.from_json({**p, "params": q})

    def to_take(self, c: Constraint, start: int, placement) -> Constraint:
        """A window's constraint (from 20 fps frame `start`, `placement`) → native frames and world coordinates:
        a drag or pin at the native frames it was made at (NATIVE), the others at the nearest native frames."""
        p = c.to_json()
        if NATIVE not in p["params"]:
            return move_constraint(c, lambda f: self.to_native(f + start), placement.to_world,
                                   placement.ground_to_world)
        q = dict(p["params"])
        frame, first, last = (int(f) for f in q.pop(NATIVE))
        joint = int(q["joint"])
        q["hold"] = [first, last]
        if c.kind == "drag":
            q["frame"] = frame
            q["to"] = placement.to_world(np.asarray(q["to"], np.float64)) + self.shift([frame], joint)[0]
        else:  # a pin: what the take shows on each held native frame when the window meets the pin
            natives = np.arange(first, last + 1)
            grid = placement.to_world(np.asarray(q["points"], np.float64))  # one per grid frame of the window's hold
            i0, i1, w = grid_pairs(natives, self.ratio, self.frames)
            lo = self.span(first, last)[0]
            lerp = grid[i0 - lo] * (1 - w[:, None]) + grid[np.minimum(i1 - lo, len(grid) - 1)] * w[:, None]
            q["points"] = lerp + self.shift(natives, joint)
        for key in ("to", "points"):
            if key in q:
                q[key] = np.round(np.asarray(q[key], np.float64), 6).tolist()
        return Constraint.from_json({**p, "params": q})


def shown_drag(motion: TakeMotion | None, preview: TakeMotion | None, c: Constraint | None, cfg: EditConfig,
               rig, constraints=()) -> TakeMotion | None:
    """The take to show for drag c (native frames, world) of the shown motion until its window's run shows a
    preview of its own (during the window's first fit): the kinematic drag (dno.motion.reach) on the native
    frames around it, its ramps scaled to the file's rate (rig: editing.rig.Rig, fps / edit_fps); None
    without a drag, a motion or `cfg.kinematic`, or once there is a preview. The joints the other drags and
    pins of `constraints` (native frames, world) hold stay there."""
    ratio = rig.fps / rig.edit_fps
    if c is None or motion is None or preview is not None or not cfg.kinematic or c.get("hold")[1] >= motion.frames:
        return None
    (lo, hi), ramp, margin = c.get("hold"), int(np.ceil(cfg.ramp * ratio)), int(np.ceil(CONTENT_MARGIN * ratio))
    a, b = max(lo - ramp - margin, 0), min(hi + ramp + margin + 1, motion.frames)
    part = reach.local_drag(motion.joints[a:b], None, c.get("joint"), lo - a, hi - a, c.get("to"), ramp, margin,
                            held_by(constraints, c, b - a, a))
    joints = np.array(motion.joints)
    joints[a:b] = part.joints
    return motion.with_joints(joints)
