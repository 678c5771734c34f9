"""Drags as the editor shows and commits them: the dragged limb put at the target by IK
(dno.motion.reach), shaped by the prior's result, with the rest of the body where it was.

- `within_reach`: a drag's target moved onto the limb's reach sphere when beyond it, with a note.
- `drag_preview` (worker) / `shown_drag` (the caller's thread, at once): the pose shown while the
  run streams; `drag_commit`: the same pose committed as the document's detail offsets of the
  run's latent, so the history entry, undo and saving work as for any edit.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dno.motion import reach
from dno.motion.skeleton import CM_PER_M
from dno.optim.criteria import CONTENT_MARGIN
from editing import constraints as cons
from editing.constraints import Constraint
from editing.motion import EditConfig, Motion, Settings
from editing.problems import EditPlan, with_detail

OUT_OF_REACH = "out of reach: moved to the reach limit"


def within_reach(c: Constraint, joints: np.ndarray) -> tuple[Constraint, str]:
    """A drag constraint whose target lies within the dragged limb's reach in joints (F, 22, 3) (moved onto
    the reach sphere when beyond it), and a note saying so ("" when it was reachable); others as they are."""
    if c.kind != "drag":
        return c, ""
    lo, hi = c.get("hold")
    drag = reach.local_drag(joints, None, c.get("joint"), lo, hi, c.get("to"), ramp=0, margin=0)
    if not drag.projected:
        return c, ""
    moved = cons.drag(c.get("joint"), c.get("frame"), tuple(float(v) for v in drag.target), tuple(c.get("hold")))
    return replace(moved, weight=c.weight, enabled=c.enabled), OUT_OF_REACH


def reach_info(c: Constraint, note: str) -> dict:
    """What a drag's entry says of its reach: projected (bool) and the note to show ({} for other edits)."""
    return {"projected": bool(note), "note": note} if c.kind == "drag" else {}


def drag_pose(start: np.ndarray, result: np.ndarray | None, c: Constraint, cfg: EditConfig) -> reach.Drag:
    """What a drag shows and commits: start (F, 22, 3) with the dragged limb shaped by the prior's
    result (F, 22, 3; None: the start's own) and put at the target (dno.motion.reach.local_drag); the
    rest of the body is the start's."""
    lo, hi = c.get("hold")
    return reach.local_drag(start, result, c.get("joint"), lo, hi, c.get("to"), cfg.ramp, CONTENT_MARGIN)


def drag_preview(plan: EditPlan, result: Motion | None) -> Motion | None:
    """The motion to show for a running drag edit (its start with the limb at the target), None for other edits."""
    if plan is None or plan.changed.kind != "drag" or not plan.settings.edit.kinematic:
        return None
    shaped = drag_pose(plan.motion.joints, None if result is None else result.joints, plan.changed, plan.settings.edit)
    return Motion(shaped.joints, plan.motion.features)


def drag_commit(prior, plan: EditPlan | None, z: np.ndarray, result: Motion | None,
                settings: Settings) -> tuple[Settings, dict]:
    """The settings that make latent z show the kinematic drag pose of the prior's result (as detail offsets,
    the import's mechanism) and the objective that pose reaches, for the entry's info; for other edits
    (`settings`, {})."""
    if drag_preview(plan, result) is None:
        return settings, {}
    shaped = drag_pose(plan.motion.joints, None if result is None else result.joints, plan.changed, plan.settings.edit)
    joint, (lo, hi) = plan.changed.get("joint"), plan.changed.get("hold")
    reached = np.linalg.norm(shaped.joints[lo:hi + 1, joint] - np.asarray(plan.changed.get("to")), axis=-1).max()
    return with_detail(prior, z, plan.settings, shaped.joints), {"objective_cm": round(float(reached) * CM_PER_M, 4)}


def shown_drag(motion: Motion | None, shown: Motion | None, c: Constraint | None, cfg: EditConfig) -> Motion | None:
    """The pose to show for drag c of the committed motion while its run streams `shown` (None before a
    step): the kinematic drag pose of that result; None without a drag, a motion or `cfg.kinematic`."""
    if c is None or motion is None or not cfg.kinematic or c.get("hold")[1] >= motion.frames:
        return None
    result = shown if shown is not None and shown.frames == motion.frames else None
    c, _ = within_reach(c, motion.joints)
    shaped = drag_pose(motion.joints, None if result is None else result.joints, c, cfg)
    return Motion(shaped.joints, motion.features)
