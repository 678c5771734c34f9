"""Damped Gauss-Newton (Levenberg-Marquardt) steps on a few point residuals of the decoded motion,
through the DDIM chain: the latent optimiser for constraints that are a handful of numbers.

A drag or a keyframe asks for some joints' x, y, z at some frames while the latent has F x 263.
One step on point residuals r(z) (R,) with Jacobian J (R, F·263),

    Δz = −Jᵀ (J Jᵀ + μ I)⁻¹ r,     μ = damping · mean(diag(J Jᵀ))

is the smallest latent change that zeroes the linearised residuals; it reaches a target in a few
steps where normalised-gradient DNO takes tens or hundreds. J comes from one forward pass and R
backward passes; Broyden's rank-one updates keep it usable along the path without recomputing it,
and `reach_limited` keeps each step inside the region where the chain is close to linear.
`solve_points` runs such steps after (or instead of) DNO; dno.optim.run.Run streams them.
A `stop()` callable abandons a step in flight between Jacobian rows and candidate decodes
(`Interrupted`), so an editor's worker is free again within one backward pass.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import torch

BACKTRACK = (1.0, 0.5, 0.25)  # fractions of a Gauss-Newton step tried, longest first
_POOLS: dict[int, ThreadPoolExecutor] = {}
Stop = Callable[[], bool] | None  # true: abandon the step in flight (None: never)


class Interrupted(Exception):
    """A Jacobian or Gauss-Newton step abandoned because its `stop()` said so; nothing it would have
    returned exists, so the caller's latent, residuals and Jacobian are as they were before it."""


def check(stop: Stop) -> None:
    """Raise Interrupted when stop() is true."""
    if stop is not None and stop():
        raise Interrupted("the step in flight was abandoned: its stop() said so")


def _pool(threads: int) -> ThreadPoolExecutor:
    """A pool of `threads` threads with one torch thread each, for Jacobian rows (backward passes on
    CPU run on the thread that asks for them, so rows on two threads use two cores)."""
    if threads not in _POOLS:
        _POOLS[threads] = ThreadPoolExecutor(threads, thread_name_prefix="jacobian",
                                             initializer=torch.set_num_threads, initargs=(1,))
    return _POOLS[threads]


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


def jacobian(joints_of: Callable[[torch.Tensor], torch.Tensor], z: torch.Tensor, res: Residuals,
             mask: torch.Tensor | None = None, threads: int = 1,
             stop: Stop = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(J (R, F·D) float64, residuals (R,) float64) at z (1, F, D); mask (1, F, 1) zeroes the columns
    of latent frames the step may not change. threads > 1 computes rows on that many threads (the same
    values: each row is its own backward pass). stop() is asked before every row (Interrupted)."""
    n = len(res)
    zz = z.detach().clone().requires_grad_(True)
    with torch.enable_grad():
        r = res.of(joints_of(zz))[0]  # (R,)

        def row(i: int) -> torch.Tensor:
            check(stop)
            # the graph is kept for every row on threads, as concurrent backward passes over one graph need
            return torch.autograd.grad(r[i], zz, retain_graph=threads > 1 or i + 1 < n)[0]

        # one backward per row through the kept graph: on a CPU this beats R stacked copies of z
        # (measured: 9 rows ≈ 1 forward + 9 backwards ≈ 0.6x the stacked batch) and torch.func.vmap
        rows = _on_pool(row, n, threads) if threads > 1 and n > 1 else [row(i) for i in range(n)]
    jac = torch.cat(rows)  # (R, F, D)
    if mask is not None:
        jac = jac * mask
    return jac.flatten(1).double(), r.detach().double()


def _on_pool(row: Callable[[int], torch.Tensor], n: int, threads: int) -> list[torch.Tensor]:
    """row(0..n-1) on the pool of `threads`; when one raises (Interrupted), the rows not started are
    cancelled, so an abandoned Jacobian leaves no backward passes queued behind it."""
    futures: list[Future] = [_pool(threads).submit(row, i) for i in range(n)]
    try:
        return [f.result() for f in futures]
    except BaseException:
        for f in futures:
            f.cancel()
        raise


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


def broyden(jac: torch.Tensor, dz: torch.Tensor, dr: torch.Tensor) -> torch.Tensor:
    """Broyden's rank-one update of a Jacobian (R, N) after a step dz (N,) changed the residuals by dr (R,):
    the secant condition J dz = dr then holds, so the next chord step follows the chain's curvature
    along the path without a fresh Jacobian (R backward passes)."""
    denom = float(dz @ dz)
    if denom <= 0:
        return jac
    return jac + torch.outer(dr - jac @ dz, dz) / denom


def reach_limited(r: torch.Tensor, res: Residuals, reach: float) -> torch.Tensor:
    """The residuals (R,) one Gauss-Newton step aims to remove: the constraint points' rows scaled so
    that no point is asked to move more than `reach` m (the anchors' rows as they are).

    The chain is close to linear only near the current latent: asked for a 60 cm wrist move in one
    linearised step, Gauss-Newton overshoots and stalls (measured: stuck at 44 cm, then 40 DNO steps),
    while a few steps of at most 10 cm each follow the curved path to the target."""
    if reach <= 0:
        return r
    n = len(res) - res.anchors
    if n <= 0:
        return r
    point = res.frames[:n] * 64 + res.joints[:n]  # rows of one (frame, joint) are one point's axes
    sq = np.zeros(int(point.max()) + 1)
    np.add.at(sq, point, r[:n].detach().numpy() ** 2)
    worst = float(np.sqrt(sq.max()))
    if worst <= reach:
        return r
    out = r.clone()
    out[:n] *= reach / worst
    return out


def same_rows(a: Residuals, b: Residuals) -> bool:
    """Whether two residual sets differ only in their targets (then a Jacobian carries over)."""
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in
                                    ((a.frames, b.frames), (a.joints, b.joints), (a.axes, b.axes)))


def keyframe_rows(frames: np.ndarray, poses: np.ndarray) -> Residuals:
    """Rows of whole poses (K, 22, 3) at frames (K,): every joint and axis."""
    k, j = np.meshgrid(np.arange(len(frames)), np.arange(poses.shape[1]), indexing="ij")
    k, j = np.repeat(k.ravel(), 3), np.repeat(j.ravel(), 3)
    axes = np.tile(np.arange(3), len(k) // 3)
    return Residuals(np.asarray(frames)[k].astype(np.int64), j.astype(np.int64), axes.astype(np.int64),
                     poses[k, j, axes].astype(np.float32))


@dataclass(frozen=True)
class Step:
    """The outcome of `gn_step`: whether a step was accepted; the latent (1, F, D), residuals (R,) and
    Jacobian to go on from; what `evaluate` returned for the last candidate tried; Jacobians computed."""

    accepted: bool
    z: torch.Tensor
    r: torch.Tensor
    jac: torch.Tensor
    payload: object
    jacobians: int


def gn_step(joints_of: Callable[[torch.Tensor], torch.Tensor],
            evaluate: Callable[[torch.Tensor], tuple[torch.Tensor, bool, object]],
            z: torch.Tensor, r: torch.Tensor | None, jac: torch.Tensor | None, rows: Residuals,
            reach: float = 0.10, damping: float = 1e-3, mask: torch.Tensor | None = None,
            threads: int = 1, stop: Stop = None) -> Step:
    """One Gauss-Newton step from latent z (1, F, D) with residuals r: a chord step on `jac` (kept
    current by Broyden updates) and, when that does not lower ‖r‖ or there is no `jac`, a step on a
    fresh Jacobian (rows on `threads` threads); each tries the BACKTRACK fractions. evaluate(z_new) →
    (residuals, finite, payload) decodes a candidate. A step is accepted only if it is finite and
    lowers ‖r‖. stop() is asked before every Jacobian row and every candidate (Interrupted)."""
    payload, jacobians = None, 0
    for fresh in (jac is None, True):  # a failed chord step retries at once with a fresh Jacobian
        if fresh:
            jac, r = jacobian(joints_of, z, rows, mask, threads, stop)
            jacobians += 1
        d = lm_step(jac, reach_limited(r, rows, reach), float(z.norm()), damping).view_as(z).to(z.dtype)
        for alpha in BACKTRACK:
            check(stop)
            z_new = z + alpha * d
            r_new, finite, payload = evaluate(z_new)
            if finite and float(r_new.norm()) < float(r.norm()):
                jac = broyden(jac, (alpha * d).flatten().double(), r_new - r)
                return Step(True, z_new.detach(), r_new, jac, payload, jacobians)
        if fresh:
            break
    return Step(False, z, r, jac, payload, jacobians)


@dataclass(frozen=True)
class PointFit:
    """What `solve_points` did: the latent (1, F, D), RMS residual (m) before and after, steps taken."""

    z: torch.Tensor
    rms_before: float
    rms_after: float
    steps: int
    jacobians: int


def solve_points(joints_of: Callable[[torch.Tensor], torch.Tensor], z: torch.Tensor, rows: Residuals,
                 iterations: int = 10, tol: float = 0.0, reach: float = 0.10, damping: float = 1e-3,
                 mask: torch.Tensor | None = None, threads: int = 1) -> PointFit:
    """`gn_step`s on `rows` from latent z (1, F, D); stops after `iterations` steps, at RMS <= tol (m), or
    when no step reduces the residuals, so the fit never gets worse."""
    def evaluate(z_new: torch.Tensor) -> tuple[torch.Tensor, bool, None]:
        with torch.no_grad():
            r_new = rows.of(joints_of(z_new))[0].double()
        return r_new, bool(torch.isfinite(r_new).all()), None

    r = evaluate(z)[0]
    rms0 = float(r.square().mean().sqrt())
    jac, steps, jacobians = None, 0, 0
    for _ in range(iterations):
        if float(r.square().mean().sqrt()) <= tol:
            break
        step = gn_step(joints_of, evaluate, z, r, jac, rows, reach, damping, mask, threads)
        jacobians += step.jacobians
        z, r, jac = step.z, step.r, step.jac
        if not step.accepted:
            break
        steps += 1
    return PointFit(z, rms0, float(r.square().mean().sqrt()), steps, jacobians)
