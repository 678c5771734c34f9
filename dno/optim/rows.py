"""The point residual rows Gauss-Newton steps (dno.optim.gauss_newton) solve for: the rows of a point
criterion, and those of an interactive edit, which adds pelvis anchors outside the edit so the root
path there stays where it was."""

from __future__ import annotations

import numpy as np

from dno.optim.criteria import AXES, CONTENT_MARGIN, Criterion, JointTarget, KeyframePose, RootPath
from dno.optim.gauss_newton import Residuals, keyframe_rows

ANCHOR_GAP = CONTENT_MARGIN + 1  # anchor frames sit just inside the content that is judged
MAX_EDIT_ROWS = 15  # more rows than this and the batched Jacobian of an edit costs more than DNO steps save


def _rows(frames, joints, axes, targets, anchors: int = 0) -> Residuals:
    return Residuals(np.asarray(frames, np.int64), np.asarray(joints, np.int64), np.asarray(axes, np.int64),
                     np.asarray(targets, np.float32), anchors)


def point_rows(criterion: Criterion, sample: int = 0, max_rows: int = 400) -> Residuals | None:
    """The rows of a point criterion for one sample: every joint and axis of a KeyframePose (global, not
    relative), the masked entries of a JointTarget, the pelvis axes of a RootPath; None for other
    criteria, no rows, or more than max_rows rows."""
    if isinstance(criterion, KeyframePose) and not criterion.relative:
        poses = criterion.poses if criterion.poses.ndim == 3 else criterion.poses[sample]
        rows = keyframe_rows(criterion.frames, poses)
    elif isinstance(criterion, JointTarget):
        mask = criterion.mask if criterion.mask.ndim == 3 else criterion.mask[sample]
        target = criterion.target if criterion.target.ndim == 3 else criterion.target[sample]
        f, j, a = np.nonzero(mask)
        rows = _rows(f, j, a, target[f, j, a])
    elif isinstance(criterion, RootPath):
        points = criterion.points if criterion.points.ndim == 2 else criterion.points[sample]
        axes = AXES[criterion.axes]
        rows = _rows(np.repeat(criterion.frames, len(axes)), np.zeros(points.size), np.tile(axes, len(points)),
                     points.ravel())
    else:
        return None
    return rows if 0 < len(rows) <= max_rows else None


def anchor_frames(frames: int, edited: list[int], gap: int = ANCHOR_GAP, last: bool = True) -> list[int]:
    """Frames `gap` before the first and after the last edited frame, and the last frame (`last`), that
    lie inside the motion and outside the edit (frame 0 is always at the origin: no anchor); the last
    frame holds the root path's end (docs/EDIT_SETTINGS.md)."""
    lo, hi = min(edited), max(edited)
    cands = {lo - gap, hi + gap} | ({frames - 1} if last else set())
    return sorted(f for f in cands if 0 < f < frames and max(lo - f, f - hi) >= gap)


def edit_rows(points: list[Criterion], reference: np.ndarray, edited: list[int], anchors: bool = True,
              max_rows: int = MAX_EDIT_ROWS) -> Residuals | None:
    """The rows of an edit's point criteria (the changed one first), then (anchors) the pelvis ground
    position at the anchor frames of `reference` (F, 22, 3); None when a criterion has no point rows
    or there are more than max_rows rows in all."""
    parts = [point_rows(c, max_rows=max_rows) for c in points]
    if not parts or any(p is None for p in parts):
        return None
    held = [(f, a) for f in anchor_frames(len(reference), edited) for a in (0, 2)] if anchors else []
    parts.append(_rows([f for f, _ in held], np.zeros(len(held)), [a for _, a in held],
                       [reference[f, 0, a] for f, a in held]))
    if sum(len(p) for p in parts) > max_rows:
        return None
    return _rows(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("frames", "joints", "axes", "targets")),
                 anchors=len(held))
