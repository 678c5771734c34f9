"""What each session command does, on the worker thread, in terms of `Core`.

Constraint edits (`upsert`, `remove`, `set_enabled`), whole-motion tasks (`generate`, `inbetween`,
`blend`, `complete`, `refine`), `import_joints`, `undo` / `redo`. Every function validates before it
changes anything, so a refused command (EditError) leaves the session as it was.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from dno.motion.skeleton import NUM_JOINTS
from dno.optim import tasks
from dno.optim.criteria import Jerk
from dno.optim.gauss_newton import keyframe_rows
from dno.optim.optimize import DNOConfig
from editing import constraints as cons
from editing.constraints import Constraint
from editing.core import Core
from editing.engine import (
    Problem,
    constraint_criterion,
    decode_motion,
    edit_problem,
    prefetch,
    task_problem,
    with_detail,
    worst_stop,
)
from editing.motion import EditConfig, EditError, Motion, Settings

Factory = Callable[[Motion, tuple[Constraint, ...]], Constraint]  # from the motion and constraints it applies to


def _upsert(current: tuple[Constraint, ...], c: Constraint) -> tuple[Constraint, ...]:
    ids = [x.id for x in current]
    return tuple(c if x.id == c.id else x for x in current) if c.id in ids else current + (c,)


def find(current: tuple[Constraint, ...], cid: str) -> Constraint:
    for c in current:
        if c.id == cid:
            return c
    names = ", ".join(c.id for c in current) or "none"
    raise EditError(f"no constraint {cid!r}; the active ones are: {names}")


def _job_settings(entry_settings: Settings, edit: EditConfig) -> Settings:
    """The entry's decoding settings (a latent's meaning) with the session's current edit settings."""
    return replace(entry_settings, edit=edit)


def _pending(core: Core) -> tuple[Motion, tuple[Constraint, ...]]:
    """The motion and constraints a command is validated against before it settles a running edit
    (an edit never changes the length, so frame checks hold for the state after settling)."""
    a = core.active
    if a is not None:
        return a.start, a.constraints
    motion, _, current, _ = core.working()
    return motion, current


def upsert(core: Core, epoch: int, key: str, label: str, factory: Factory, edit: EditConfig, run: bool) -> None:
    """Add or change constraint `key`; optimise for it (run) or just record it (a pin of what is there)."""
    base, pending = _pending(core)
    factory(base, pending).criterion(base.frames)  # validate before anything changes
    a = core.active
    if a is not None and a.kind == "edit" and a.key == key and run:
        c = factory(a.start, a.constraints)
        constraints = _upsert(a.constraints, c)
        a.run.retarget(edit_problem(a.settings, a.start, a.start_z, constraints, c))
        a.constraints, a.label = constraints, label
        return
    core.settle()
    motion, z, current, settings = core.working()
    c = factory(motion, current)  # built on the committed motion: a pin holds what is there now
    constraints = _upsert(current, c)
    if not run:
        core.commit(z, constraints, settings, label, core.current.seed, {"reason": "recorded"})
        return
    settings = _job_settings(settings, edit)
    problem = edit_problem(settings, motion, z, constraints, c)
    core.start("edit", key, label, z, problem, constraints, settings, core.current.seed, epoch, start=motion)
    core.active.run.adopt(core.prefetched)
    core.prefetched = None


def grab(core: Core, epoch: int, joint: int, frame: int, hold: tuple[int, int] | None, edit: EditConfig) -> None:
    """A handle was grabbed: open a gesture (its drags commit as one history entry) and compute the
    Gauss-Newton Jacobian of dragging it while the user has not moved yet, so the drag's first
    update needs no backward pass (skipped while an optimisation runs)."""
    if core.history.current is None:
        return
    c = cons.drag(joint, frame, (0.0, 0.0, 0.0), hold)
    core.open_gesture(c.id)
    if core.active is not None:
        return
    motion, z, current, settings = core.working()
    c = cons.drag(joint, frame, tuple(float(v) for v in motion.joints[frame, joint]), hold)
    settings = _job_settings(settings, edit)
    core.prefetched = prefetch(core.prior, settings, edit_problem(settings, motion, z, _upsert(current, c), c))


def remove(core: Core, epoch: int, cid: str) -> None:
    find(_pending(core)[1], cid)
    core.settle()
    _, z, current, settings = core.working()
    c = find(current, cid)
    core.commit(z, tuple(x for x in current if x.id != cid), settings, f"remove {c.label}", core.current.seed)


def set_enabled(core: Core, epoch: int, cid: str, enabled: bool | None, edit: EditConfig) -> None:
    """Toggle (enabled None) or set a constraint; turning one on optimises for it."""
    find(_pending(core)[1], cid)
    core.settle()
    motion, z, current, settings = core.working()
    c = find(current, cid)
    on = (not c.enabled) if enabled is None else enabled
    if on == c.enabled:
        return
    constraints = tuple(x.with_enabled(on) if x.id == cid else x for x in current)
    label = f"{'enable' if on else 'disable'} {c.label}"
    if not on:
        core.commit(z, constraints, settings, label, core.current.seed)
        return
    settings = _job_settings(settings, edit)
    problem = edit_problem(settings, motion, z, constraints, c.with_enabled(True))
    core.start("edit", cid, label, z, problem, constraints, settings, core.current.seed, epoch, start=motion)


def set_weight(core: Core, epoch: int, cid: str, weight: float, edit: EditConfig) -> None:
    """Change a constraint's weight; an enabled one is optimised for again under the new weight."""
    cons.check_weight(weight)
    find(_pending(core)[1], cid)
    core.settle()
    motion, z, current, settings = core.working()
    c = find(current, cid)
    if c.weight == float(weight):
        return
    c = c.with_weight(weight)
    constraints = tuple(c if x.id == cid else x for x in current)
    label = f"weight {weight:g} for {c.label}"
    if not c.enabled:
        core.commit(z, constraints, settings, label, core.current.seed)
        return
    settings = _job_settings(settings, edit)
    problem = edit_problem(settings, motion, z, constraints, c)
    core.start("edit", cid, label, z, problem, constraints, settings, core.current.seed, epoch, start=motion)


# --- whole-motion tasks ---------------------------------------------------------------------

def _check_length(core: Core, frames: int) -> None:
    limit = core.prior.model.cfg.max_frames
    if not 2 <= frames <= limit:
        raise EditError(f"a motion must have 2..{limit} frames for this prior, got {frames}; "
                        f"pick a shorter length or trim the motion")


def generate(core: Core, epoch: int, seed: int, frames: int, settings: Settings) -> None:
    """A fresh motion from the prior: the seeded latent, decoded (no optimisation)."""
    _check_length(core, frames)
    try:
        core.prior.label(settings.content, settings.style)
    except ValueError as e:
        raise EditError(str(e)) from e
    core.settle()
    settings = settings.without_detail()
    z = tasks.random_latent(1, frames, seed)[0].numpy()
    name = " ".join(x for x in (settings.content, settings.style) if x) or "motion"
    core.commit(z, (), settings, f"generate {name} (seed {seed}, {frames} frames)", seed, {"reason": "sampled"})


def _run_task(core: Core, epoch: int, label: str, frames: int, problem: Problem, constraints: tuple[Constraint, ...],
              settings: Settings, seed: int) -> None:
    """A new motion from a fresh latent: it has no imported detail (the task's targets already hold
    what the user sees)."""
    settings = settings.without_detail()
    z0 = tasks.random_latent(1, frames, seed)[0].numpy()
    core.start("task", None, label, z0, problem, constraints, settings, seed, epoch)


def inbetween(core: Core, epoch: int, start: np.ndarray | None, end: np.ndarray | None, frames: int | None,
              seed: int, edit: EditConfig) -> None:
    """A new motion through keyframe poses at its first and last frames (defaults: the current
    motion's). The start pose must be in the prior's placement: pelvis over the origin, facing +Z."""
    frames = frames or _pending(core)[0].frames
    _check_length(core, frames)
    core.settle()
    motion, _, _, settings = core.working()
    start = motion.joints[0] if start is None else np.asarray(start, np.float32)
    end = motion.joints[-1] if end is None else np.asarray(end, np.float32)
    keys = (cons.keyframe(0, start), cons.keyframe(frames - 1, end))
    settings = _job_settings(settings, edit)
    polish = keyframe_rows(np.array([0, frames - 1]), np.stack([start, end]))  # both key poses
    criterion = constraint_criterion(keys, frames) + Jerk(weight=tasks.INBETWEEN_JERK)  # as dno.optim.tasks.inbetween
    problem = task_problem(settings, criterion, worst_stop(keys, frames), seed, polish,
                           lambda_decorr=tasks.SPARSE_DECORR)
    _run_task(core, epoch, f"in-between ({frames} frames)", frames, problem, keys, settings, seed)


def blend(core: Core, epoch: int, other: np.ndarray, window: int, seed: int, edit: EditConfig) -> None:
    """The current motion, then `other` (F', 22, 3) placed where it ends, with a `window`-frame transition."""
    _check_length(core, _pending(core)[0].frames + len(other))
    core.settle()
    motion, _, _, settings = core.working()
    task, _ = tasks.blend(motion.joints[None], other[None], window=window, seed=seed)
    settings = _job_settings(settings, edit)
    problem = task_problem(settings, task.criterion, task.stop, seed, lambda_decorr=task.cfg.lambda_decorr)
    _run_task(core, epoch, f"blend (+{len(other)} frames)", motion.frames + len(other), problem, (), settings, seed)


def complete(core: Core, epoch: int, joints: tuple[int, ...], seed: int, edit: EditConfig) -> None:
    """A new motion that keeps only the chosen joints (every frame) of the current one."""
    _pending(core)
    core.settle()
    motion, _, _, settings = core.working()
    observed = np.zeros((1, motion.frames, NUM_JOINTS), bool)
    observed[:, :, list(joints)] = True
    target = tasks.dense_target(motion.joints[None], observed)
    settings = _job_settings(settings, edit)
    problem = task_problem(settings, target, target, seed)
    _run_task(core, epoch, f"complete from {len(joints)} joints", motion.frames, problem, (), settings, seed)


def refine(core: Core, epoch: int, seed: int, edit: EditConfig) -> None:
    """Re-derive the current motion from a fresh latent with dense targets on every joint: the prior
    cleans up what the targets leave open (the paper's motion refinement, for noisy imports)."""
    _pending(core)
    core.settle()
    motion, _, _, settings = core.working()
    target = tasks.refinement(motion.joints[None]).criterion
    settings = _job_settings(settings, edit)
    _run_task(core, epoch, "refine", motion.frames, task_problem(settings, target, None, seed), (), settings, seed)


# --- import, undo, redo ---------------------------------------------------------------------

def import_joints(core: Core, epoch: int, joints: np.ndarray, label: str, settings: Settings) -> None:
    """Motion → latent: a start latent (`fit_start`), then a dense DNO fit (streamed, cancellable) to every joint."""
    _check_length(core, len(joints))
    core.settle()
    settings = replace(settings, content=None, style=None, detail=None)  # imports are unlabelled motions
    z0 = fit_start(core.prior, joints, settings)
    cfg = settings.edit
    if cfg.fit_steps == 0:
        if cfg.keep_detail:
            settings = with_detail(core.prior, z0, settings, joints)
        core.commit(z0, (), settings, label, 0, {"reason": "inverted"})
        return
    target = tasks.dense_target(joints[None], np.ones((1, len(joints), NUM_JOINTS), bool))
    dno_cfg = DNOConfig(steps=cfg.fit_steps, lr=0.05, warmup=min(10, cfg.fit_steps), ddim_steps=settings.ddim_steps)
    problem = Problem(target, target, (cfg.fit_tol_cm / 100.0) ** 2, cfg.fit_steps, dno_cfg)
    core.start("import", None, label, z0, problem, (), settings, 0, epoch, goal=np.asarray(joints, np.float32))


def fit_start(prior, joints: np.ndarray, settings: Settings) -> np.ndarray:
    """The start latent (F, 263) of an import's fit: DDIM inversion of joints (F, 22, 3), or a seeded
    standard normal latent, whichever decodes closer. (With 1-2 DDIM steps the inversion is the
    clean features scaled by sqrt(alpha_bar) at t = 999, nearly zero, far from the prior's inputs.)"""
    inverted = tasks.invert(prior, joints[None], settings.ddim_steps)[0].numpy()
    noise = tasks.random_latent(1, len(joints), seed=0)[0].numpy()

    def error(z: np.ndarray) -> float:
        try:
            return float(np.linalg.norm(decode_motion(prior, z, settings).joints - joints, axis=-1).mean())
        except EditError:  # decodes to a non-finite motion
            return np.inf

    return min((inverted, noise), key=error)


def undo(core: Core, epoch: int) -> None:
    core.settle()
    core.move(core.history.undo(), "undo")


def redo(core: Core, epoch: int) -> None:
    core.settle()
    core.move(core.history.redo(), "redo")
