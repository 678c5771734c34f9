"""Latent inverse kinematics for edits: the point residuals a drag, pin or path becomes, plus pelvis
anchors at frames outside the edit so the root path there stays where it was. The Gauss-Newton
steps on them are dno.optim.gauss_newton's; editing.engine.Run runs them first and falls back to DNO
steps when they do not converge.
"""

from __future__ import annotations

import numpy as np

from dno.optim.gauss_newton import Residuals
from editing.constraints import Constraint

ANCHOR_GAP = 21  # anchor frames sit this far outside the edit (content is judged > 20 frames away)
MAX_ROWS = 15  # more residual rows than this and the batched Jacobian costs more than DNO steps save


def point_rows(c: Constraint) -> list[tuple[int, int, int, float]]:
    """(frame, joint, axis, target) rows of a point constraint; [] for kinds that are not points."""
    p = dict(c.params)
    if c.kind == "drag":
        first, last = p["hold"]
        return [(f, p["joint"], a, p["to"][a]) for f in range(first, last + 1) for a in range(3)]
    if c.kind == "pin":
        first, _ = p["hold"]
        return [(first + i, p["joint"], a, pt[a]) for i, pt in enumerate(p["points"]) for a in range(3)]
    if c.kind == "path":
        return [(f, 0, a, pt[k]) for f, pt in zip(p["frames"], p["points"], strict=True) for k, a in enumerate((0, 2))]
    return []


def anchor_frames(frames: int, edited: list[int], gap: int = ANCHOR_GAP, last: bool = True) -> list[int]:
    """Frames `gap` before the first and after the last edited frame, and the last frame (`last`), that
    lie inside the motion and outside the edit (frame 0 is always at the origin: no anchor). Without
    the last frame the p95 root drift of bench.edit's drags rose from 1.4 to 4.8 cm."""
    lo, hi = min(edited), max(edited)
    cands = {lo - gap, hi + gap} | ({frames - 1} if last else set())
    return sorted(f for f in cands if 0 < f < frames and max(lo - f, f - hi) >= gap)


def edit_residuals(changed: Constraint, others: tuple[Constraint, ...], reference: np.ndarray,
                   edited: list[int], anchors: bool = True) -> Residuals | None:
    """The residuals of a point edit (drag / path) plus the other enabled point constraints and (anchors)
    the pelvis ground position at anchor frames of `reference` (F, 22, 3); None when the edit is not
    a point edit or has too many rows."""
    rows = point_rows(changed)
    if not rows or changed.kind == "pin":
        return None
    for c in others:
        if c.enabled and c.id != changed.id:
            more = point_rows(c)
            if not more and c.kind != "obstacle":  # a keyframe: leave the run to DNO
                return None
            rows += more
    held = [(f, 0, a, float(reference[f, 0, a])) for f in anchor_frames(len(reference), edited) for a in (0, 2)]
    rows += held if anchors else []
    if len(rows) > MAX_ROWS:
        return None
    f, j, a, t = (np.array(v) for v in zip(*rows, strict=True))
    return Residuals(f.astype(np.int64), j.astype(np.int64), a.astype(np.int64), t.astype(np.float32),
                     len(held) if anchors else 0)
