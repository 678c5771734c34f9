"""How local a joint edit stayed: the figures `bench.app` and `bench.edit` report for a drag.

All take the motion before and after the edit, joints (F, 22, 3) metres, the dragged joint and the
edited frames lo..hi. Figures are in cm:
- objective_cm: the dragged joint's distance from its target at the edited frames (largest);
- content_p95_cm: p95 over every joint at frames more than CONTENT_MARGIN from the edit;
- pose_cm {median, p95}: at the edited frames, every joint outside the dragged limb's chain
  (`limb_chain`; for a wrist: the pelvis, legs and feet);
- planted_foot_cm: the largest move of a foot (ankle or toe) at any frame it was in contact before
  (low and slow, as foot skating counts contact), feet of the dragged limb excepted.
"""

from __future__ import annotations

import numpy as np

from dno.evaluation.metrics import SKATE_HEIGHT, SKATE_SPEED
from dno.motion.footlock import LEGS
from dno.motion.reach import UPPER_BODY, descendants
from dno.motion.skeleton import CM_PER_M, FPS, KINEMATIC_CHAINS, NUM_JOINTS
from dno.optim.criteria import CONTENT_MARGIN


def limb_chain(joint: int) -> tuple[int, ...]:
    """The joints a drag of `joint` may move: for a leg joint, that leg from the hip; for an arm, the
    spine or the head, the upper body (it leans to carry an arm), so the pelvis, legs and feet are
    outside it, as the editor's brief counts them for a wrist."""
    for chain in KINEMATIC_CHAINS[:2]:  # the legs
        if joint in chain:
            return chain[1:]
    return (UPPER_BODY, *descendants(UPPER_BODY)) if joint else ()


def planted(joints: np.ndarray, toe: int) -> np.ndarray:
    """(F,) whether the toe of joints (F, 22, 3) is in contact: below SKATE_HEIGHT and slower than
    SKATE_SPEED over the floor (speed from the neighbouring frames)."""
    p = joints[:, toe]
    speed = np.linalg.norm(np.gradient(p[:, [0, 2]], axis=0), axis=-1) * FPS
    return (p[:, 1] < SKATE_HEIGHT) & (speed < SKATE_SPEED)


def drag_figures(before: np.ndarray, after: np.ndarray, joint: int, lo: int, hi: int, target) -> dict:
    """The figures of the module docstring for a drag of `joint` to target (3,) over frames lo..hi."""
    before, after = np.asarray(before, np.float64), np.asarray(after, np.float64)
    moved = np.linalg.norm(after - before, axis=-1) * CM_PER_M  # (F, 22)
    frames = np.arange(len(before))
    far = np.maximum(lo - frames, frames - hi) > CONTENT_MARGIN
    chain = set(limb_chain(joint))
    outside = [j for j in range(NUM_JOINTS) if j not in chain]
    pose = moved[lo:hi + 1][:, outside].ravel()
    feet = []
    for leg in LEGS:
        if joint in leg:
            continue
        contact = planted(before, leg[3])
        if contact.any():
            feet.append(float(moved[contact][:, [leg[2], leg[3]]].max()))
    reached = np.linalg.norm(after[lo:hi + 1, joint] - np.asarray(target, np.float64), axis=-1).max()
    return {"objective_cm": round(float(reached * CM_PER_M), 3),
            "content_p95_cm": round(float(np.percentile(moved[far], 95)), 3) if far.any() else None,
            "pose_cm": {"median": round(float(np.median(pose)), 3), "p95": round(float(np.percentile(pose, 95)), 3)},
            "planted_foot_cm": round(max(feet), 3) if feet else 0.0}


def summarise(rows: list[dict]) -> dict:
    """Median / p95 / max of drag_figures rows, as the benches report them."""
    def col(get):
        return np.array([np.nan if get(r) is None else get(r) for r in rows], float)

    obj, content = col(lambda r: r["objective_cm"]), col(lambda r: r["content_p95_cm"])
    pose_med, pose_p95 = col(lambda r: r["pose_cm"]["median"]), col(lambda r: r["pose_cm"]["p95"])
    feet = col(lambda r: r["planted_foot_cm"])
    return {"objective_cm": round(float(np.nanmedian(obj)), 3), "objective_max_cm": round(float(np.nanmax(obj)), 3),
            "content_p95_cm": round(float(np.nanmedian(content)), 3),
            "pose_cm": {"median": round(float(np.nanmedian(pose_med)), 3), "p95": round(float(np.nanmax(pose_p95)), 3)},
            "planted_foot_cm": round(float(np.nanmax(feet)), 3)}
