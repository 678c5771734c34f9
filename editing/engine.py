"""The torch side of the session: decoding latents, and DNO problems for edits and whole-motion tasks.

An edit's problem (`edit_problem`) is the sum of the enabled constraints' criteria plus content
preservation of the motion the edit started from — its ground-relative pose and its root path,
released around the frames of the constraint that changed — and stops when that constraint is
within `EditConfig.tol_cm`. The run is warm-started from the current latent, with a constant
learning rate after a warm-up of a few steps (see `EditConfig`).

Only the session's worker thread calls into this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from dno.motion.representation import joints_to_features
from dno.optim.criteria import ContentPreservation, Criterion
from dno.optim.gauss_newton import Residuals, gn_step, jacobian, same_rows
from dno.optim.optimize import DNO, DNOConfig, StepInfo
from dno.prior.diffusion import ddim_sample, ddim_timesteps
from editing.constraints import Constraint
from editing.motion import Detail, EditError, Motion, Settings
from editing.solver import edit_residuals


def denoiser_for(prior, settings: Settings):
    """The (x_t, t) → x0 function of the settings' labels (the plain model when unlabelled)."""
    cond = prior.label(settings.content, settings.style)
    return prior.denoiser(**cond, guidance=settings.guidance) if cond else prior.model


class DetailPrior:
    """A prior whose decoded joints carry a document's `Detail` offsets; everything else is the prior's.
    DNO, Gauss-Newton and the criteria then all see the motion the user sees."""

    def __init__(self, prior, detail: Detail):
        self.prior, self.detail = prior, detail
        self._offsets = torch.from_numpy(np.array(detail.offsets))

    def __getattr__(self, name: str):
        return getattr(self.prior, name)

    def to_joints(self, x: torch.Tensor) -> torch.Tensor:
        joints = self.prior.to_joints(x)
        if joints.shape[-3] != self.detail.frames:
            raise EditError(f"a {joints.shape[-3]}-frame latent cannot carry the {self.detail.frames}-frame detail "
                            f"of this document")
        return joints + self._offsets.to(joints.dtype)


def prior_for(prior, settings: Settings):
    """The prior as a document with these settings decodes: with its detail offsets, if any."""
    if settings.detail is None:
        return prior
    base = prior.prior if isinstance(prior, DetailPrior) else prior
    return DetailPrior(base, settings.detail)


def with_detail(prior, z: np.ndarray, settings: Settings, joints: np.ndarray) -> Settings:
    """Settings whose detail offsets make latent z decode exactly to joints (F, 22, 3)."""
    plain = settings.without_detail()
    fitted = decode_motion(prior, z, plain).joints
    return replace(plain, detail=Detail(np.asarray(joints, np.float32) - fitted))


def decode_motion(prior, z: np.ndarray, settings: Settings) -> Motion:
    """Latent z (F, 263) → its Motion under `settings` (deterministic: the same z gives the same bits).

    With detail offsets the features are recomputed from the joints, so the two stay one motion."""
    if z.ndim != 2 or z.shape[0] > prior.model.cfg.max_frames:
        raise EditError(f"a latent must be (F <= {prior.model.cfg.max_frames}, 263), got {z.shape}")
    if settings.detail is not None and settings.detail.frames != z.shape[0]:
        raise EditError(f"a {z.shape[0]}-frame latent cannot carry the {settings.detail.frames}-frame detail offsets")
    with torch.no_grad():
        x = ddim_sample(denoiser_for(prior, settings), torch.from_numpy(np.array(z, np.float32))[None],
                        ddim_timesteps(settings.ddim_steps))
        joints = prior_for(prior, settings).to_joints(x)[0].numpy()
        features = prior.denormalize(x)[0].numpy()
    if not (np.all(np.isfinite(joints)) and np.all(np.isfinite(features))):
        raise EditError("the latent decodes to a non-finite motion; undo, or reload the motion")
    if settings.detail is not None:
        features = joints_to_features(joints, prior.offsets).astype(np.float32)
    return Motion(joints, features)


@dataclass(frozen=True)
class Problem:
    """One DNO run's criterion, its stop criterion and tolerance (m², RMS² of the stop's points), its
    step budget (per target), its config, and the anchor of the λ_cont term."""

    criterion: Criterion
    stop: Criterion | None
    tol: float
    budget: int
    cfg: DNOConfig
    z_start: np.ndarray | None = None
    frame_mask: np.ndarray | None = None  # (F,) 0/1: latent frames the run may change (None: all)
    residuals: Residuals | None = None  # point residuals for Gauss-Newton steps (None: DNO only)
    gn_iterations: int = 0
    gn_damping: float = 1e-3
    anchor_tol: float = 0.03  # m: how far a pelvis anchor may be off when the run stops
    gn_reach: float = 0.10  # m: a Gauss-Newton step asks each point to move at most this far
    gn_threads: int = 1  # threads computing a Jacobian's rows
    polish: Residuals | None = None  # point rows for Gauss-Newton steps after the DNO budget (tasks)
    polish_iterations: int = 0


def window_mask(frames: int, edited: list[int], window: int) -> np.ndarray | None:
    """(F,) 1 within `window` frames of an edited frame, else 0; None when window <= 0 or nothing is edited."""
    if window <= 0 or not edited:
        return None
    dist = np.abs(np.arange(frames)[:, None] - np.asarray(edited)[None]).min(axis=1)
    return (dist <= window).astype(np.float32)


@dataclass(frozen=True, eq=False)
class Worst(Criterion):
    """The largest of several criteria per sample: a run stops when every constraint is met."""

    terms: tuple[Criterion, ...]

    def loss(self, joints: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        return torch.stack([t.loss(joints, features) for t in self.terms]).amax(dim=0)


def worst_stop(constraints: tuple[Constraint, ...], frames: int) -> Criterion | None:
    """The stop criterion of a constraint set: the worst enabled constraint (None when none)."""
    stops = tuple(c.stop_criterion(frames) for c in constraints if c.enabled)
    return Worst(stops) if stops else None


def constraint_criterion(constraints: tuple[Constraint, ...], frames: int) -> Criterion | None:
    """The sum of the enabled constraints' criteria (None when there are none)."""
    crits = [c.criterion(frames) for c in constraints if c.enabled]
    total = None
    for c in crits:
        total = c if total is None else total + c
    return total


def edit_problem(settings: Settings, motion: Motion, z: np.ndarray, constraints: tuple[Constraint, ...],
                 changed: Constraint) -> Problem:
    """An interactive edit of `motion` (decoded from z) after `changed` joined / changed `constraints`:
    all enabled constraints plus content preservation released around `changed`; it stops when the
    worst enabled constraint is within tol."""
    cfg = settings.edit
    frames = motion.frames
    target = constraint_criterion(constraints, frames)
    if target is None:
        raise EditError("there is no enabled constraint to optimise for")
    crit = target
    if cfg.content_weight > 0:
        hold = cfg.hold_root and changed.kind in ("drag", "pin", "keyframe")
        crit = crit + ContentPreservation.around(motion.joints, changed.edited_frames(motion.joints), cfg.ramp,
                                                 hold_root=hold, pose_weight=cfg.content_weight,
                                                 root_weight=cfg.content_weight)
    dno_cfg = DNOConfig(steps=10**6, lr=cfg.lr, warmup=cfg.warmup, cosine=False, lambda_decorr=cfg.lambda_decorr,
                        lambda_cont=cfg.lambda_cont, ddim_steps=settings.ddim_steps, optimizer=cfg.optimizer,
                        momentum=cfg.momentum)
    edited = changed.edited_frames(motion.joints)
    residuals = edit_residuals(changed, constraints, motion.joints, edited, cfg.gn_anchors) \
        if cfg.solver == "gauss-newton" else None
    return Problem(crit, worst_stop(constraints, frames), (cfg.tol_cm / 100.0) ** 2, cfg.max_steps, dno_cfg, z,
                   window_mask(frames, edited, cfg.window), residuals, cfg.gn_iterations, cfg.gn_damping,
                   cfg.anchor_tol_cm / 100.0, cfg.gn_reach_cm / 100.0, cfg.gn_threads)


def task_problem(settings: Settings, criterion: Criterion, stop: Criterion | None, seed: int,
                 polish: Residuals | None = None, lambda_decorr: float = 1e3) -> Problem:
    """A whole-motion task (in-between, blend, completion, refinement) from a fresh latent: the paper's
    cosine schedule over `task_steps`, with a short warm-up; then, if the stop is not met and the task
    has point rows (`polish`, e.g. key poses), up to `task_gn_iterations` Gauss-Newton steps on them."""
    cfg = settings.edit
    dno_cfg = DNOConfig(steps=cfg.task_steps, lr=cfg.task_lr, warmup=min(10, cfg.task_steps // 10),
                        lambda_decorr=lambda_decorr, ddim_steps=settings.ddim_steps, seed=seed)
    tol = (cfg.tol_cm / 100.0) ** 2 if stop is not None else 0.0
    return Problem(criterion, stop, tol, cfg.task_steps, dno_cfg, gn_reach=cfg.gn_reach_cm / 100.0,
                   gn_threads=cfg.gn_threads, gn_damping=cfg.gn_damping, polish=polish,
                   polish_iterations=cfg.task_gn_iterations)


@dataclass(frozen=True, eq=False)
class Prefetch:
    """A Gauss-Newton Jacobian computed before an edit arrives (when a handle is grabbed), valid for
    one latent z (F, 263), one set of residual rows and one frame mask."""

    z: np.ndarray
    residuals: Residuals
    mask: np.ndarray | None
    jac: torch.Tensor
    r: torch.Tensor


def prefetch(prior, settings: Settings, problem: Problem) -> Prefetch | None:
    """The Jacobian of `problem`'s residuals at its start latent (None without residuals)."""
    if problem.residuals is None or problem.z_start is None:
        return None
    run = Run(prior, settings, problem.z_start, problem)
    jac, r = jacobian(lambda zz: run.prior.to_joints(run.dno.decode(zz)), run.dno.z[:1], problem.residuals,
                      run.dno.grad_mask, problem.gn_threads)
    return Prefetch(np.array(problem.z_start), problem.residuals, problem.frame_mask, jac, r)


class Run:
    """An optimisation stepped by the worker: Gauss-Newton steps first when the problem has point
    residuals (at most `gn_iterations` per target), then DNO steps. It remembers the latent of the
    newest finite decoded motion (what was last shown), which is what a commit stores."""

    def __init__(self, prior, settings: Settings, z0: np.ndarray, problem: Problem):
        start = None if problem.z_start is None else torch.from_numpy(np.array(problem.z_start))[None]
        prior = prior_for(prior, settings)
        self.prior = prior
        # the update moves only the latent frames of the edit's window, so an edit cannot rewrite
        # the latent far from where it acts
        self.dno = DNO(prior, problem.criterion, torch.from_numpy(np.array(z0, np.float32))[None], problem.cfg,
                       z_start=start, stop=problem.stop, denoiser=denoiser_for(prior, settings),
                       grad_mask=problem.frame_mask)
        self.problem = problem
        self.left = problem.budget
        self.gn_left = problem.gn_iterations if problem.residuals is not None else 0
        self._jac: torch.Tensor | None = None  # the kept Gauss-Newton Jacobian and residuals at dno.z
        self._r: torch.Tensor | None = None
        self.shown_z = np.array(z0, np.float32)
        self.last: StepInfo | None = None
        self.steps = 0
        self.polish_left = problem.polish_iterations if problem.polish is not None else 0
        self.polishing = False

    def step(self) -> StepInfo:
        """One Gauss-Newton or DNO step; returns what it decoded."""
        if self.left <= 0 and self.polish_left > 0:
            self._start_polish()
        self.steps += 1
        self.left -= 1
        if self.gn_left > 0:
            self.gn_left -= 1
            return self._gauss_newton()
        z_in = self.dno.z[0].detach().numpy().copy()
        self._jac = None  # z moves without Gauss-Newton: a kept Jacobian would be stale
        info = self.dno.step()  # decodes z_in, then updates z
        if not info.reverted:
            self.shown_z, self.last = z_in, info
        return info

    def _start_polish(self) -> None:
        """The DNO budget is spent: Gauss-Newton steps on the polish rows from the latent last shown."""
        self.problem = replace(self.problem, residuals=self.problem.polish)
        self.gn_left = self.left = self.polish_left
        self.polish_left, self.polishing = 0, True
        self.dno.z = torch.from_numpy(self.shown_z.copy())[None]
        self._jac = None

    def adopt(self, pre: Prefetch | None) -> bool:
        """Start from a prefetched Jacobian if it was computed for this latent, rows and mask."""
        res, mask = self.problem.residuals, self.problem.frame_mask
        if pre is None or res is None or self.steps or not same_rows(pre.residuals, res) \
                or not np.array_equal(pre.z, self.shown_z) \
                or (mask is None) != (pre.mask is None) or (mask is not None and not np.array_equal(mask, pre.mask)):
            return False
        self._jac = pre.jac
        self._r = pre.r + torch.as_tensor(pre.residuals.targets - res.targets, dtype=pre.r.dtype)
        return True

    def _gauss_newton(self) -> StepInfo:
        """A Gauss-Newton step with backtracking, then a plain decode of the new latent (the info shows
        the updated motion; a rejected try is marked reverted, so it is never shown).

        The Jacobian is kept and reused (a chord step, forward passes only) while that keeps reducing
        the residuals; when it does not, a fresh one is computed in the same step; when that fails too,
        DNO steps take over from the last good latent.
        """
        res = self.problem.residuals

        def evaluate(z_new: torch.Tensor) -> tuple[torch.Tensor, bool, StepInfo]:
            info, r_new = self._try(z_new, res)
            return r_new, not info.reverted, info

        step = gn_step(lambda zz: self.prior.to_joints(self.dno.decode(zz)), evaluate, self.dno.z[:1], self._r,
                       self._jac, res, self.problem.gn_reach, self.problem.gn_damping, self.dno.grad_mask,
                       self.problem.gn_threads)
        if step.accepted:
            self.dno.z, self._r, self._jac = step.z, step.r, step.jac
            self.shown_z, self.last = step.z[0].numpy().copy(), step.payload
            return step.payload
        self.gn_left = 0  # not converging: DNO steps from the last good latent
        if self.polishing:  # ... unless DNO's schedule is already spent: then the run is over
            self.left = 0
        self._jac = None
        return replace(step.payload, reverted=(0,))  # keeps the last good motion on screen

    def _try(self, z_new: torch.Tensor, res: Residuals) -> tuple[StepInfo, torch.Tensor]:
        """Decode a candidate latent: (its StepInfo, marked reverted unless finite; residuals)."""
        with torch.no_grad():
            x = self.dno.decode(z_new)
            joints = self.prior.to_joints(x)
            crit = self.problem.criterion.loss(joints, x).numpy()
            stop = self.problem.stop.loss(joints, x).numpy() if self.problem.stop is not None else None
            r_new = res.of(joints)[0].double()
        finite = bool(torch.isfinite(joints).all() and torch.isfinite(r_new).all())
        terms = {"criterion": crit, "decorr": np.zeros(1), "cont": np.zeros(1), "total": crit}
        info = StepInfo(self.steps, 0.0, terms, np.zeros(1), x, joints.numpy(), np.zeros(1, int),
                        () if finite else (0,), stop)
        return info, r_new

    def retarget(self, problem: Problem) -> None:
        """Follow a moved target (a coalesced drag update): same z and Adam state, a fresh budget."""
        old = self.problem.residuals
        self.dno.update_criterion(problem.criterion, problem.stop)
        self.dno.set_grad_mask(problem.frame_mask)
        self.problem = problem
        self.left = problem.budget
        self.gn_left = problem.gn_iterations if problem.residuals is not None else 0
        self.last = None  # the old target's error says nothing about the new one
        keep = self._jac is not None and old is not None and problem.residuals is not None and \
            same_rows(old, problem.residuals)
        if keep:  # the same rows at the same z: only the residuals move with the target
            self._r = self._r + torch.as_tensor(old.targets - problem.residuals.targets, dtype=self._r.dtype)
        else:
            self._jac = None

    @property
    def objective(self) -> float:
        """RMS distance (m) of the stop criterion at the newest shown step (inf before any)."""
        if self.last is None or self.last.stop_loss is None:
            return math.inf
        return float(np.sqrt(max(0.0, float(self.last.stop_loss[0]))))

    def _anchors_hold(self) -> bool:
        """While Gauss-Newton steps run, the pelvis anchors must also be within the tolerance."""
        res = self.problem.residuals
        if self.gn_left <= 0 or res is None or not res.anchors or self._r is None:
            return True
        return float(self._r[-res.anchors:].abs().max()) <= self.problem.anchor_tol

    @property
    def reason(self) -> str:
        """Why the run is over ("tol" | "steps"), or "" while it should go on."""
        if self.problem.tol > 0 and self.objective ** 2 <= self.problem.tol and self._anchors_hold():
            return "tol"
        return "steps" if self.left <= 0 and self.polish_left <= 0 else ""
