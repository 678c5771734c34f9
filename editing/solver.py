"""Latent inverse kinematics: damped Gauss-Newton steps on a few point residuals through the DDIM chain.

A drag asks for a handful of numbers (a joint's x, y, z at a frame) while the latent has F x 263.
One Levenberg-Marquardt step on point residuals r(z) (R,) with Jacobian J (R, F·263),

    Δz = −Jᵀ (J Jᵀ + μ I)⁻¹ r,     μ = damping · mean(diag(J Jᵀ))

is the smallest latent change that zeroes the linearised residuals; it reaches a drag target in one
to three steps where normalised-gradient DNO takes tens. Residual rows also hold the pelvis's ground
position at anchor frames outside the edit, so the root path there stays where it was. J comes from
one forward pass and R backward passes. This is an optimiser of the same latent DNO
optimises (it runs first; DNO steps take over if it does not converge, see editing.engine.Run).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from editing.constraints import Constraint

ANCHOR_GAP = 21  # anchor frames sit this far outside the edit (content is judged > 20 frames away)
MAX_ROWS = 15  # more residual rows than this and the batched Jacobian costs more than DNO steps save


@dataclass(frozen=True)
class Residuals:
    """R point residuals: joints[b, frames[r], joints[r], axes[r]] − targets[r], as (B, R)."""

    frames: np.ndarray
    joints: np.ndarray
    axes: np.ndarray
    targets: np.ndarray
    anchors: int = 0  # the last `anchors` rows hold the pelvis at anchor frames

    def __len__(self) -> int:
        return len(self.frames)

    def of(self, joints: torch.Tensor) -> torch.Tensor:
        """joints (B, F, 22, 3) → residuals (B, R) in metres."""
        picked = joints[:, self.frames, self.joints, self.axes]
        return picked - torch.as_tensor(self.targets, dtype=joints.dtype)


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


def jacobian(joints_of: Callable[[torch.Tensor], torch.Tensor], z: torch.Tensor, res: Residuals,
             mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(J (R, F·D) float64, residuals (R,) float64) at z (1, F, D); mask (1, F, 1) zeroes the columns
    of latent frames the step may not change."""
    n = len(res)
    zz = z.detach().clone().requires_grad_(True)
    with torch.enable_grad():
        r = res.of(joints_of(zz))[0]  # (R,)
        # one backward per row through the kept graph: on a CPU this beats R stacked copies of z
        # (measured: 9 rows ≈ 1 forward + 9 backwards ≈ 0.6x the stacked batch) and torch.func.vmap
        rows = [torch.autograd.grad(r[i], zz, retain_graph=i + 1 < n)[0] for i in range(n)]
    jac = torch.cat(rows)  # (R, F, D)
    if mask is not None:
        jac = jac * mask
    return jac.flatten(1).double(), r.detach().double()


def lm_step(J: torch.Tensor, r: torch.Tensor, z_norm: float, damping: float = 1e-3,
            max_step: float = 0.1) -> torch.Tensor:
    """Δz (F·D,) float64 = −Jᵀ (J Jᵀ + μ I)⁻¹ r with μ = damping · mean(diag(J Jᵀ)), its norm capped at
    max_step · ‖z‖ (a trust region for a chain that is not linear far out)."""
    jjt = J @ J.T
    mu = damping * float(jjt.diagonal().mean().clamp_min(1e-12))
    try:
        dz = -(J.T @ torch.linalg.solve(jjt + mu * torch.eye(len(r), dtype=J.dtype), r))
    except torch.linalg.LinAlgError:  # a degenerate Jacobian (e.g. all zero): no step
        return torch.zeros_like(J[0])
    norm, limit = float(dz.norm()), max_step * z_norm
    return dz * (limit / norm) if norm > limit > 0 else dz


def same_rows(a: Residuals, b: Residuals) -> bool:
    """Whether two residual sets differ only in their targets (then a Jacobian carries over)."""
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in
                                    ((a.frames, b.frames), (a.joints, b.joints), (a.axes, b.axes)))
