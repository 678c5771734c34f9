"""The streamed optimisation of an editor: decoding latents, a run's problem, and `Run`, which a
worker steps one Gauss-Newton or DNO step at a time (the editor's document calls nothing else of torch).

Inputs are plain: a `Decoding` (DDIM chain, labels, detail offsets as an array), criteria, row arrays
and a `DNOConfig`; what comes back is numpy (`Motion`, `StepProgress`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from dno.motion.motion import Motion
from dno.motion.representation import joints_to_features
from dno.optim.criteria import Criterion
from dno.optim.gauss_newton import Interrupted, Residuals, Stop, check, gn_step, jacobian, same_rows
from dno.optim.optimize import DNO, DNOConfig, StepInfo
from dno.prior.diffusion import ddim_sample, ddim_timesteps


class DecodeError(ValueError):
    """A latent that does not decode to a usable motion (its message says what to do)."""


def set_threads(threads: int) -> None:
    """Torch threads of the calling thread (OpenMP thread counts are per calling thread)."""
    torch.set_num_threads(threads)


@dataclass(frozen=True, eq=False)
class Decoding:
    """How a latent becomes a motion: the DDIM chain (or the prior's one-call student instead, which
    ddim_steps and guidance do not apply to), the prior's labels and their guidance scale, and detail
    offsets (F, 22, 3) metres added to every decoded joint (None: none)."""

    ddim_steps: int = 2
    content: str | None = None
    style: str | None = None
    guidance: float = 1.0
    offsets: np.ndarray | None = None
    student: bool = False


def denoiser_for(prior, decoding: Decoding):
    """The (x_t, t) → x0 function of the decoding's labels (the plain model when unlabelled), the
    student's when the decoding asks for it (a DecodeError if the prior has none)."""
    cond = prior.label(decoding.content, decoding.style)
    if decoding.student:
        if prior.student is None:
            raise DecodeError("this motion decodes through the prior's one-call student, and this prior has none: "
                              "load a prior that carries one (`python -m dno.prior.distill --export`) or turn the "
                              "student setting off")
        return prior.student_denoiser(**cond)
    return prior.denoiser(**cond, guidance=decoding.guidance) if cond else prior.model


def timesteps_for(prior, decoding: Decoding) -> list[int]:
    """The diffusion steps of the decoding's chain: the student's (one call or two), or ddim_steps evenly spaced."""
    return prior.student_timesteps() if decoding.student else ddim_timesteps(decoding.ddim_steps)


class DetailPrior:
    """A prior whose decoded joints carry detail offsets (F, 22, 3); everything else is the prior's.
    DNO, Gauss-Newton and the criteria then all see the motion the user sees."""

    def __init__(self, prior, offsets: np.ndarray):
        self.prior, self.frames = prior, len(offsets)
        self._offsets = torch.from_numpy(np.array(offsets, np.float32))

    def __getattr__(self, name: str):
        return getattr(self.prior, name)

    def to_joints(self, x: torch.Tensor) -> torch.Tensor:
        joints = self.prior.to_joints(x)
        if joints.shape[-3] != self.frames:
            raise DecodeError(f"a {joints.shape[-3]}-frame latent cannot carry the {self.frames}-frame detail "
                              f"of this document")
        return joints + self._offsets.to(joints.dtype)


def prior_for(prior, decoding: Decoding):
    """The prior as this decoding sees it: with its detail offsets, if any."""
    if decoding.offsets is None:
        return prior
    base = prior.prior if isinstance(prior, DetailPrior) else prior
    return DetailPrior(base, decoding.offsets)


def decode_motion(prior, z: np.ndarray, decoding: Decoding) -> Motion:
    """Latent z (F, 263) → its Motion (deterministic: the same z gives the same bits). With detail
    offsets the features are recomputed from the joints, so the two stay one motion."""
    if z.ndim != 2 or z.shape[0] > prior.model.cfg.max_frames:
        raise DecodeError(f"a latent must be (F <= {prior.model.cfg.max_frames}, 263), got {z.shape}")
    detail = decoding.offsets
    if detail is not None and len(detail) != z.shape[0]:
        raise DecodeError(f"a {z.shape[0]}-frame latent cannot carry the {len(detail)}-frame detail offsets")
    with torch.no_grad():
        x = ddim_sample(denoiser_for(prior, decoding), torch.from_numpy(np.array(z, np.float32))[None],
                        timesteps_for(prior, decoding))
        joints = prior_for(prior, decoding).to_joints(x)[0].numpy()
        features = prior.denormalize(x)[0].numpy()
    if not (np.all(np.isfinite(joints)) and np.all(np.isfinite(features))):
        raise DecodeError("the latent decodes to a non-finite motion; undo, or reload the motion")
    if detail is not None:
        features = joints_to_features(joints, prior.offsets).astype(np.float32)
    return Motion(joints, features)


def detail_offsets(prior, z: np.ndarray, decoding: Decoding, joints: np.ndarray) -> np.ndarray:
    """The offsets (F, 22, 3) that make latent z decode exactly to joints (F, 22, 3)."""
    fitted = decode_motion(prior, z, replace(decoding, offsets=None)).joints
    return np.asarray(joints, np.float32) - fitted


@dataclass(frozen=True)
class Problem:
    """One run's criterion, its stop criterion and tolerance (m², RMS² of the stop's points), its
    step budget (per target), its config, and the anchor of the λ_cont term. A lead criterion opens
    the run: its steps count in the budget, and each phase has its own warm-up and cosine schedule."""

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
    settle_s: float = 0.0  # > 0: the run ends this long after its newest target (the shown pose is kinematic)
    keep_best: bool = False  # a spent budget ends on the step of the lowest stop loss, not the last (short task runs)
    time_budget_s: float = 0.0  # > 0: the budget is also spent once a step ends this long after the run began
    lead: Criterion | None = None  # the first lead_steps DNO steps minimise this instead of `criterion` ...
    lead_steps: int = 0  # ... then `criterion` from the lead's shown latent of the lowest stop loss (or the start)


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


@dataclass(frozen=True)
class StepProgress:
    """One streamed step as plain numbers: what a GUI shows and plots."""

    step: int  # steps the run has taken
    budget: int  # steps it may take for its current target
    total: float  # the loss DNO minimises (criterion and regularisers)
    criterion: float
    objective_cm: float | None  # RMS distance of the stop criterion's points (None before one is known)
    terms: tuple[tuple[str, float], ...]  # every loss term by name
    reverted: bool  # the step's motion was not finite: the last finite one is still shown


@dataclass(frozen=True, eq=False)
class Prefetch:
    """A Gauss-Newton Jacobian computed before an edit arrives (when a handle is grabbed), valid for
    one latent z (F, 263), one set of residual rows and one frame mask."""

    z: np.ndarray
    residuals: Residuals
    mask: np.ndarray | None
    jac: torch.Tensor
    r: torch.Tensor


def prefetch(prior, decoding: Decoding, problem: Problem) -> Prefetch | None:
    """The Jacobian of `problem`'s residuals at its start latent (None without residuals)."""
    if problem.residuals is None or problem.z_start is None:
        return None
    run = Run(prior, decoding, problem.z_start, problem)
    jac, r = jacobian(lambda zz: run.prior.to_joints(run.dno.decode(zz)), run.dno.z[:1], problem.residuals,
                      run.dno.grad_mask, problem.gn_threads)
    return Prefetch(np.array(problem.z_start), problem.residuals, problem.frame_mask, jac, r)


class Run:
    """An optimisation stepped by a worker: Gauss-Newton steps first when the problem has point
    residuals (at most `gn_iterations` per target), then DNO steps. It remembers the latent of the
    newest finite decoded motion (what was last shown, `preview`), which is what a commit stores."""

    def __init__(self, prior, decoding: Decoding, z0: np.ndarray, problem: Problem):
        start = None if problem.z_start is None else torch.from_numpy(np.array(problem.z_start))[None]
        prior = prior_for(prior, decoding)
        self.prior, self._z_start, self._denoiser = prior, start, denoiser_for(prior, decoding)
        if decoding.student:  # the run decodes as its document does: DNO then calls the student once
            problem = replace(problem, cfg=replace(problem.cfg, student=True))
        self.problem = problem
        self.leading = problem.lead is not None and problem.lead_steps > 0  # in the lead phase
        self.dno = self._new_dno(problem.lead, z0, replace(problem.cfg, steps=problem.lead_steps)) if self.leading \
            else self._new_dno(problem.criterion, z0, problem.cfg)
        self.left = problem.budget
        self.gn_left = problem.gn_iterations if problem.residuals is not None else 0
        self._jac: torch.Tensor | None = None  # the kept Gauss-Newton Jacobian and residuals at dno.z
        self._r: torch.Tensor | None = None
        self.shown_z = np.array(z0, np.float32)
        self.last: StepInfo | None = None
        self.preview: Motion | None = None  # the newest finite decoded motion
        self.steps = 0
        self.polish_left = problem.polish_iterations if problem.polish is not None else 0
        self.polishing = False
        self.targeted = self.began = time.perf_counter()  # when the newest target arrived, when the run began
        self.timed_out = False  # a step ended after time_budget_s
        self._best: tuple[float, np.ndarray, StepInfo | None, Motion | None] = (math.inf, self.shown_z, None, None)
        self._lead_best: tuple[float, np.ndarray] = (math.inf, self.shown_z)  # stop loss, shown latent

    def _new_dno(self, criterion: Criterion, z: np.ndarray, cfg: DNOConfig) -> DNO:
        # the update moves only the latent frames of the edit's window, so an edit cannot rewrite
        # the latent far from where it acts
        return DNO(self.prior, criterion, torch.from_numpy(np.array(z, np.float32))[None], cfg,
                   z_start=self._z_start, stop=self.problem.stop, denoiser=self._denoiser,
                   grad_mask=self.problem.frame_mask)

    def step(self, stop: Stop = None) -> StepProgress:
        """One Gauss-Newton or DNO step; `preview` shows what it decoded unless that was not finite.
        stop() true while it runs abandons it between Jacobian rows, candidate decodes or before a DNO
        step (dno.optim.gauss_newton.Interrupted is raised): the run is then as it was before the step."""
        if self.left <= 0 and self.polish_left > 0:
            self._start_polish()
        counters = self.steps, self.left, self.gn_left
        try:
            return self._step(stop)
        except Interrupted:
            self.steps, self.left, self.gn_left = counters
            raise

    def _step(self, stop: Stop) -> StepProgress:
        self.steps += 1
        self.left -= 1
        if self.gn_left > 0:
            self.gn_left -= 1
            info = self._gauss_newton(stop)
        else:
            check(stop)
            z_in = self.dno.z[0].detach().numpy().copy()
            self._jac = None  # z moves without Gauss-Newton: a kept Jacobian would be stale
            info = self.dno.step()  # decodes z_in, then updates z
            if not info.reverted:
                self.shown_z, self.last = z_in, info
        if not info.reverted:
            self.preview = Motion(info.joints[0], self.prior.denormalize(info.x[0]).numpy())
        self.timed_out = 0 < self.problem.time_budget_s <= time.perf_counter() - self.began
        if self.leading:
            self._lead()
        if self.problem.keep_best:
            self._show_best()
        return self._progress(info)

    def _lead(self) -> None:
        """In the lead phase: remember the shown latent of the lowest stop loss; after lead_steps steps, go on
        with the main criterion from that latent (the start when the lead brought the motion no closer), with
        fresh Adam moments and schedule for the rest of the budget. (Ending the lead sooner once it stops
        bringing the motion closer lost the travelling clips, whose error rises before it falls.)"""
        if self.objective < self._lead_best[0]:
            self._lead_best = (self.objective, self.shown_z)
        if self.steps < self.problem.lead_steps:
            return
        self.leading = False
        rest = replace(self.problem.cfg, steps=max(1, self.left))
        self.dno = self._new_dno(self.problem.criterion, self._lead_best[1], rest)

    def _show_best(self) -> None:
        """Remember the shown step of the lowest stop loss; once the budget is spent, show that one."""
        if self.objective < self._best[0]:
            self._best = (self.objective, self.shown_z, self.last, self.preview)
        if (self.timed_out or self.left <= 0 and self.polish_left <= 0) and self._best[2] is not None:
            _, self.shown_z, self.last, self.preview = self._best

    def _progress(self, info: StepInfo) -> StepProgress:
        row = int(info.best_trial[0]) * len(info.best_trial)  # rows are trial * B + sample; sample 0
        terms = tuple((name, float(v[row])) for name, v in info.terms.items())
        total = float(info.terms["total"][row])
        obj = self.objective
        return StepProgress(self.steps, self.problem.budget, total, float(info.terms.get("criterion", [total])[row]),
                            obj * 100.0 if math.isfinite(obj) else None, terms, bool(info.reverted))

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

    def _gauss_newton(self, stop: Stop = None) -> StepInfo:
        """A Gauss-Newton step with backtracking, then a plain decode of the new latent (the info shows
        the updated motion; a rejected try is marked reverted, so it is never shown). The Jacobian is
        kept while chord steps keep reducing the residuals; when a fresh one fails too, DNO steps take
        over from the last good latent."""
        res = self.problem.residuals

        def evaluate(z_new: torch.Tensor) -> tuple[torch.Tensor, bool, StepInfo]:
            info, r_new = self._try(z_new, res)
            return r_new, not info.reverted, info

        step = gn_step(lambda zz: self.prior.to_joints(self.dno.decode(zz)), evaluate, self.dno.z[:1], self._r,
                       self._jac, res, self.problem.gn_reach, self.problem.gn_damping, self.dno.grad_mask,
                       self.problem.gn_threads, stop)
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
        self.leading = False  # a new target is the main criterion's
        self.dno.update_criterion(problem.criterion, problem.stop)
        self.dno.set_grad_mask(problem.frame_mask)
        self.problem = problem
        self.left = problem.budget
        self.gn_left = problem.gn_iterations if problem.residuals is not None else 0
        self.last = None  # the old target's error says nothing about the new one
        self.targeted = time.perf_counter()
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

    @property
    def settled(self) -> bool:
        """Whether settle_s has passed since the newest target (and a step was taken). Ask it only when no
        newer target is waiting: a step can take longer than settle_s while the next target is queued."""
        return 0 < self.problem.settle_s <= time.perf_counter() - self.targeted and self.steps > 0

    def _anchors_hold(self) -> bool:
        """While Gauss-Newton steps run, the pelvis anchors must also be within the tolerance."""
        res = self.problem.residuals
        if self.gn_left <= 0 or res is None or not res.anchors or self._r is None:
            return True
        return float(self._r[-res.anchors:].abs().max()) <= self.problem.anchor_tol

    @property
    def reason(self) -> str:
        """Why the run is over ("tol" | "steps" | "time"), or "" while it should go on."""
        if self.problem.tol > 0 and self.objective ** 2 <= self.problem.tol and self._anchors_hold():
            return "tol"
        return "steps" if self.left <= 0 and self.polish_left <= 0 else "time" if self.timed_out else ""
