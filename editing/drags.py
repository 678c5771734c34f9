"""Drags as the editor shows and commits them: the dragged limb put at the target by IK
(dno.motion.reach), shaped by the prior's result, with the rest of the body where it was.

- `within_reach`: a drag's target moved onto the limb's reach sphere when beyond it, with a note.
- `drag_preview` (worker) / `shown_drag` (the caller's thread, at once): the pose shown while the
  run streams; `drag_commit`: the same pose committed as the document's detail offsets of the
  run's latent, so the history entry, undo and saving work as for any edit.
- `miss_note`: why an edit ended above its tolerance (the entry's info "note").
"""

from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np

from dno.motion import reach
from dno.motion.skeleton import CM_PER_M
from dno.optim.criteria import CONTENT_MARGIN
from editing.constraints import Constraint
from editing.motion import EditConfig, Motion, Settings
from editing.problems import EditPlan, warped

OUT_OF_REACH = "out of reach: moved to the reach limit"
_REACHED: dict[tuple[int, Constraint], tuple[np.ndarray, tuple[Constraint, str]]] = {}  # within_reach's last answers
_REACHED_LOCK = threading.Lock()
REACHED_KEPT = 8  # answers kept: one drag target is asked about by the UI, the worker's update and each step


def within_reach(c: Constraint, joints: np.ndarray) -> tuple[Constraint, str]:
    """A drag constraint whose target lies within the dragged limb's reach in joints (F, 22, 3) (moved onto
    the reach sphere when beyond it), and a note saying so ("" when it was reachable); others as they are."""
    if c.kind != "drag":
        return c, ""
    key = (id(joints), c)
    with _REACHED_LOCK:
        kept = _REACHED.get(key)
    if kept is not None and kept[0] is joints:  # the same array (held by the entry, so its id is not reused)
        return kept[1]
    lo, hi = c.get("hold")
    drag = reach.local_drag(joints[lo:hi + 1], None, c.get("joint"), 0, hi - lo, c.get("to"), ramp=0, margin=0)
    answer = c, ""
    if drag.projected:
        to = tuple(float(v) for v in drag.target)  # every other param (a take's native frames) and the id kept
        answer = replace(c, params=tuple((k, to if k == "to" else v) for k, v in c.params)), OUT_OF_REACH
    with _REACHED_LOCK:
        _REACHED[key] = (joints, answer)
        while len(_REACHED) > REACHED_KEPT:
            del _REACHED[next(iter(_REACHED))]
    return answer


def reach_info(c: Constraint, note: str) -> dict:
    """What a drag's entry says of its reach: projected (bool) and the note to show ({} for other edits)."""
    return {"projected": bool(note), "note": note} if c.kind == "drag" else {}


def held_by(constraints, c: Constraint, frames: int, offset: int = 0) -> tuple[reach.Held, ...]:
    """The joints the enabled drags and pins of `constraints` other than c hold (dno.motion.reach.Held), on
    frames 0..frames-1 of a motion whose frame 0 is their frame `offset`; those held elsewhere are left out."""
    held = []
    for other in constraints:
        if not other.enabled or other.id == c.id or other.kind not in ("drag", "pin"):
            continue
        lo, hi = (f - offset for f in other.get("hold"))
        if lo < 0 or hi >= frames:
            continue
        points = np.asarray(other.get("points") if other.kind == "pin" else [other.get("to")] * (hi - lo + 1))
        held.append(reach.Held(int(other.get("joint")), lo, hi, points.astype(np.float64)))
    return tuple(held)


def drag_pose(start: np.ndarray, result: np.ndarray | None, c: Constraint, cfg: EditConfig,
              constraints=()) -> reach.Drag:
    """What a drag shows and commits: start (F, 22, 3) with the dragged limb shaped by the prior's
    result (F, 22, 3; None: the start's own) and put at the target (dno.motion.reach.local_drag); the
    rest of the body is the start's, the joints the other drags and pins of `constraints` hold kept there."""
    lo, hi = c.get("hold")
    return reach.local_drag(start, result, c.get("joint"), lo, hi, c.get("to"), cfg.ramp, CONTENT_MARGIN,
                            held_by(constraints, c, len(start)))


def _kinematic_drag(plan: EditPlan | None) -> bool:
    """Whether plan is a drag edit shown and committed as its kinematic pose."""
    return plan is not None and plan.changed.kind == "drag" and plan.settings.edit.kinematic


def drag_preview(plan: EditPlan, result: Motion | None) -> Motion | None:
    """The motion to show for a running drag edit (its start with the limb at the target), None for other edits."""
    if not _kinematic_drag(plan):
        return None
    shaped = drag_pose(plan.motion.joints, None if result is None else result.joints, plan.changed, plan.settings.edit,
                       plan.constraints)
    return Motion(shaped.joints, plan.motion.features)


def drag_commit(plan: EditPlan | None, result: Motion | None, settings: Settings) -> tuple[Settings, dict]:
    """The settings that make the run's latent show the kinematic drag pose of its result (as detail
    offsets, the import's mechanism) and the objective that pose reaches, for the entry's info; for
    other edits (`settings`, {}). result is the latent's decoded motion (None: the run never stepped,
    so the latent is the plan's start); the plain decode is that minus the old detail, so no decode runs."""
    if not _kinematic_drag(plan):
        return settings, {}
    decoded = plan.motion if result is None else result
    shaped = drag_pose(plan.motion.joints, None if result is None else result.joints, plan.changed, plan.settings.edit,
                       plan.constraints)
    joint, (lo, hi) = plan.changed.get("joint"), plan.changed.get("hold")
    reached = np.linalg.norm(shaped.joints[lo:hi + 1, joint] - np.asarray(plan.changed.get("to")), axis=-1).max()
    return warped(plan.settings, decoded, shaped.joints), {"objective_cm": round(float(reached) * CM_PER_M, 4)}


def shown_drag(motion: Motion | None, shown: Motion | None, c: Constraint | None, cfg: EditConfig,
               constraints=()) -> Motion | None:
    """The pose to show for drag c of the committed motion while its run streams `shown` (None before a
    step): the kinematic drag pose of that result, the joints the other drags and pins of `constraints` hold
    kept there; None without a drag, a motion or `cfg.kinematic`."""
    if c is None or motion is None or not cfg.kinematic or c.get("hold")[1] >= motion.frames:
        return None
    result = shown if shown is not None and shown.frames == motion.frames else None
    c, _ = within_reach(c, motion.joints)
    shaped = drag_pose(motion.joints, None if result is None else result.joints, c, cfg, constraints)
    return Motion(shaped.joints, motion.features)


STEPS_RAN_OUT = "steps ran out: continue?"


def miss_note(plan: EditPlan | None, info: dict) -> str:
    """Why an edit's run ended above its tolerance, for the UI to show ("" when it met it or cannot
    tell): an unreachable target, two enabled constraints that pull against each other (the changed
    one and the first other, an obstacle first), or a step budget that ran out."""
    if info.get("note"):
        return info["note"]
    objective = info.get("objective_cm")
    if plan is None or objective is None or info.get("reason") == "superseded":
        return ""
    if objective <= plan.settings.edit.tol_cm:
        return ""
    others = sorted((c for c in plan.constraints if c.enabled and c.id != plan.changed.id),
                    key=lambda c: c.kind != "obstacle")
    if others:
        return f"two constraints pull against each other: {plan.changed.label} and {others[0].label}"
    return STEPS_RAN_OUT
