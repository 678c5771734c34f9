"""The editor's words in dno's terms: a document's Settings as a `Decoding`, its constraints as the
criteria, rows and `Problem` of a streamed run (dno.optim.run), and the whole-motion tasks'.

An edit's problem is the sum of the enabled constraints' criteria plus content preservation of the
motion the edit started from (its ground-relative pose and root path, released around the frames
of the constraint that changed); it stops when the worst enabled constraint is within
`EditConfig.tol_cm`. Each constraint's criteria are built once (`EditPlan`): a moved drag target
rebuilds only its own.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from dno.motion import warp
from dno.motion.skeleton import CM_PER_M, NUM_JOINTS
from dno.optim import tasks
from dno.optim.criteria import ContentPreservation, Criterion, Jerk
from dno.optim.gauss_newton import Residuals, keyframe_rows
from dno.optim.offsets import solve_offsets
from dno.optim.optimize import DNOConfig
from dno.optim.rows import edit_rows
from dno.optim.run import DecodeError, Problem, Worst, decode_motion, detail_offsets, window_mask
from editing import constraints as cons
from editing.constraints import Constraint
from editing.motion import Detail, EditError, Motion, Settings

Terms = tuple[Criterion, Criterion]  # (criterion times its weight, stop criterion) of one constraint


@contextmanager
def refused():
    """Report a latent that does not decode as an EditError (the session's refusal)."""
    try:
        yield
    except DecodeError as e:
        raise EditError(str(e)) from e


def decode(prior, z: np.ndarray, settings: Settings) -> Motion:
    """Latent z (F, 263) → its Motion under `settings`."""
    with refused():
        return decode_motion(prior, z, settings.decoding)


def with_detail(prior, z: np.ndarray, settings: Settings, joints: np.ndarray) -> Settings:
    """Settings whose detail offsets make latent z decode exactly to joints (F, 22, 3)."""
    plain = settings.without_detail()
    with refused():
        return replace(plain, detail=Detail(detail_offsets(prior, z, plain.decoding, joints)))


def _sum(criteria: list[Criterion]) -> Criterion | None:
    return functools.reduce(operator.add, criteria) if criteria else None


def constraint_criterion(constraints: tuple[Constraint, ...], frames: int) -> Criterion | None:
    """The sum of the enabled constraints' criteria (None when there are none)."""
    return _sum([c.criterion(frames) for c in constraints if c.enabled])


def worst_stop(constraints: tuple[Constraint, ...], frames: int) -> Criterion | None:
    """The stop criterion of a constraint set: the worst enabled constraint (None when none)."""
    stops = tuple(c.stop_criterion(frames) for c in constraints if c.enabled)
    return Worst(stops) if stops else None


def _gauss_newton_rows(changed: Constraint, constraints: tuple[Constraint, ...], terms: dict[str, Terms],
                       reference: np.ndarray, edited: list[int], anchors: bool) -> Residuals | None:
    """The point rows of a drag or path edit and the other enabled point constraints; None for other
    edits, or when a keyframe is enabled (leave the run to DNO)."""
    if changed.kind not in ("drag", "path"):
        return None
    others = [c for c in constraints if c.enabled and c.id != changed.id and c.kind != "obstacle"]
    if any(c.kind == "keyframe" for c in others):
        return None
    return edit_rows([terms[c.id][1] for c in (changed, *others)], reference, edited, anchors)


@dataclass(frozen=True, eq=False)
class EditPlan:
    """An edit's problem and what it was built from: the start motion (F, 22, 3 joints) and latent, the
    constraints, the one that changed, each enabled constraint's `Terms` by id, the frames the change
    edits and the content term around them."""

    settings: Settings
    motion: Motion
    z: np.ndarray
    constraints: tuple[Constraint, ...]
    changed: Constraint
    terms: dict[str, Terms]
    edited: tuple[int, ...]
    content: Criterion | None
    problem: Problem

    def retarget(self, changed: Constraint, terms: Terms) -> EditPlan:
        """The plan after `changed` (the same id) moved: only its own terms and rows are rebuilt while it
        edits the same frames."""
        constraints = upsert(self.constraints, changed)
        if tuple(changed.edited_frames(self.motion.joints)) != self.edited:
            return plan_edit(self.settings, self.motion, self.z, constraints, changed, terms)
        return _assemble(self.settings, self.motion, self.z, constraints, changed, {**self.terms, changed.id: terms},
                         self.edited, self.content)


def upsert(current: tuple[Constraint, ...], c: Constraint) -> tuple[Constraint, ...]:
    """`current` with `c` in place of the constraint of its id, or added at the end."""
    ids = [x.id for x in current]
    return tuple(c if x.id == c.id else x for x in current) if c.id in ids else current + (c,)


def plan_edit(settings: Settings, motion: Motion, z: np.ndarray, constraints: tuple[Constraint, ...],
              changed: Constraint, changed_terms: Terms | None = None) -> EditPlan:
    """An interactive edit of `motion` (decoded from z) after `changed` (whose terms may be given)
    joined or changed `constraints`."""
    cfg, frames = settings.edit, motion.frames
    terms = {c.id: c.terms(frames) for c in constraints if c.enabled and c.id != changed.id}
    terms[changed.id] = changed_terms or changed.terms(frames)
    edited = tuple(changed.edited_frames(motion.joints))
    content = None
    if cfg.content_weight > 0:
        hold = cfg.hold_root and changed.kind in ("drag", "pin", "keyframe")
        content = ContentPreservation.around(motion.joints, list(edited), cfg.ramp, hold_root=hold,
                                             pose_weight=cfg.content_weight, root_weight=cfg.content_weight)
    return _assemble(settings, motion, z, constraints, changed, terms, edited, content)


def _assemble(settings: Settings, motion: Motion, z: np.ndarray, constraints: tuple[Constraint, ...],
              changed: Constraint, terms: dict[str, Terms], edited: tuple[int, ...],
              content: Criterion | None) -> EditPlan:
    cfg, enabled = settings.edit, [c for c in constraints if c.enabled]
    target = _sum([terms[c.id][0] for c in enabled])
    if target is None:
        raise EditError("there is no enabled constraint to optimise for")
    criterion = target + content if content is not None else target
    dno_cfg = DNOConfig(steps=10**6, lr=cfg.lr, warmup=cfg.warmup, cosine=False, lambda_decorr=cfg.lambda_decorr,
                        lambda_cont=cfg.lambda_cont, ddim_steps=settings.ddim_steps, optimizer=cfg.optimizer,
                        momentum=cfg.momentum)
    residuals = _gauss_newton_rows(changed, constraints, terms, motion.joints, list(edited), cfg.gn_anchors) \
        if cfg.solver == "gauss-newton" else None
    problem = Problem(criterion, Worst(tuple(terms[c.id][1] for c in enabled)), (cfg.tol_cm / 100.0) ** 2,
                      cfg.max_steps, dno_cfg, z, window_mask(motion.frames, list(edited), cfg.window), residuals,
                      cfg.gn_iterations, cfg.gn_damping, cfg.anchor_tol_cm / 100.0, cfg.gn_reach_cm / 100.0,
                      cfg.gn_threads, settle_s=cfg.settle_s if changed.kind == "drag" and cfg.kinematic else 0.0)
    return EditPlan(settings, motion, z, constraints, changed, terms, edited, content, problem)


# --- whole-motion tasks and imports ---------------------------------------------------------

def task_problem(settings: Settings, criterion: Criterion, stop: Criterion | None, seed: int,
                 polish: Residuals | None = None, lambda_decorr: float = 1e3) -> Problem:
    """A whole-motion task from a fresh latent: the paper's cosine schedule over `task_steps`, with a
    short warm-up; then, if the stop is not met and the task has point rows (`polish`, e.g. key
    poses), up to `task_gn_iterations` Gauss-Newton steps on them."""
    cfg = settings.edit
    dno_cfg = DNOConfig(steps=cfg.task_steps, lr=cfg.task_lr, warmup=min(10, cfg.task_steps // 10),
                        lambda_decorr=lambda_decorr, ddim_steps=settings.ddim_steps, seed=seed)
    tol = (cfg.task_tol_cm / 100.0) ** 2 if stop is not None else 0.0
    return Problem(criterion, stop, tol, cfg.task_steps, dno_cfg, gn_reach=cfg.gn_reach_cm / 100.0,
                   gn_threads=cfg.gn_threads, gn_damping=cfg.gn_damping, polish=polish,
                   polish_iterations=cfg.task_gn_iterations)


def warp_problem(settings: Settings, criterion: Criterion, stop: Criterion, seed: int, lambda_decorr: float,
                 warm: bool) -> Problem:
    """A task's short run before its motion warp (`warp_keys`, `warp_seam`): `task_warp_steps` DNO steps
    (lr decaying by a cosine; `task_warm_lr` from a warm start, which it should not leave far) or as many
    as `task_warp_s` allows, ending on the step whose stop is lowest, or once the stop is within `task_tol_cm`."""
    cfg = settings.edit
    steps = cfg.task_warp_steps
    dno_cfg = DNOConfig(steps=steps, lr=cfg.task_warm_lr if warm else cfg.task_lr, warmup=min(2, steps - 1),
                        lambda_decorr=lambda_decorr, ddim_steps=settings.ddim_steps, seed=seed)
    return Problem(criterion, stop, (cfg.task_tol_cm / 100.0) ** 2, steps, dno_cfg, keep_best=True,
                   time_budget_s=cfg.task_warp_s)


def inbetween_problem(settings: Settings, start: np.ndarray, end: np.ndarray, frames: int, seed: int,
                      warm: bool = False) -> tuple[Problem, tuple[Constraint, ...]]:
    """Keyframe poses (22, 3) at the first and last of `frames`, with a Jerk term as
    dno.optim.tasks.inbetween's. With `task_warp_steps`: a short DNO run (`warp_problem`) that a warp
    finishes (`warp_keys`). Without: from a fresh latent, DNO steps, then Gauss-Newton steps on both key
    poses; from a `warm` start (a latent that already decodes near the keys, `inbetween_start`):
    Gauss-Newton steps on the key poses first, DNO steps if they stall, then Gauss-Newton again.
    Returns (problem, keys)."""
    keys = (cons.keyframe(0, start), cons.keyframe(frames - 1, end))
    criterion = constraint_criterion(keys, frames) + Jerk(weight=tasks.INBETWEEN_JERK)
    if settings.edit.task_warp_steps > 0:
        return warp_problem(settings, criterion, worst_stop(keys, frames), seed, tasks.SPARSE_DECORR, warm), keys
    rows = keyframe_rows(np.array([0, frames - 1]), np.stack([start, end]))
    problem = task_problem(settings, criterion, worst_stop(keys, frames), seed, rows,
                           lambda_decorr=tasks.SPARSE_DECORR)
    if warm:
        gn = settings.edit.task_gn_iterations
        problem = replace(problem, residuals=rows, gn_iterations=gn, budget=problem.budget + gn)
    return problem, keys


def stretch(frames: int, to: int) -> np.ndarray:
    """(to,) indices into `frames` frames spread evenly over `to` frames (the nearest frame; the first and
    last map to the first and last)."""
    return np.round(np.linspace(0, frames - 1, to)).astype(int)


def resampled(settings: Settings, frames: int) -> Settings:
    """`settings` for a motion of `frames` frames: detail offsets of another length resampled in time
    (linearly, so retiming adds no steps to them), a latent resampled by `stretch` then decodes near the
    motion the user sees, retimed."""
    detail = settings.detail
    if detail is None or detail.frames == frames:
        return settings
    at = np.linspace(0, detail.frames - 1, frames)
    lo = np.minimum(np.floor(at).astype(int), detail.frames - 2)
    w = (at - lo)[:, None, None]
    offsets = (1 - w) * detail.offsets[lo] + w * detail.offsets[lo + 1]
    return replace(settings, detail=Detail(offsets.astype(np.float32)))


def inbetween_start(prior, settings: Settings, current: np.ndarray | None, start: np.ndarray, end: np.ndarray,
                    frames: int, seed: int) -> tuple[np.ndarray, bool]:
    """The start latent (F, 263) of an in-between and whether it is warm: the current motion's latent
    (F0, 263; resampled in time to `frames` when F0 differs, `stretch`, for a warped in-between) with the
    seed's noise mixed in away from the keys (dno.optim.tasks.warm_latent), or the seed's plain noise,
    whichever decodes closer to the key poses start, end (22, 3): the warm one under `settings` (the
    document's, its detail `resampled` alike: a warm run edits the motion the user sees), the noise without
    detail."""
    noise = random_latent(frames, seed)
    if current is None or len(current) != frames and settings.edit.task_warp_steps <= 0:
        return noise, False  # the long path (no warp) starts warm only at the document's own length, as measured
    current = np.asarray(current, np.float32)[stretch(len(current), frames)]
    warm = tasks.warm_latent(current[None], seed)[0].numpy()
    keys = np.stack([start, end])

    def error(z: np.ndarray, under: Settings) -> float:
        try:
            return float(np.linalg.norm(decode(prior, z, under).joints[[0, -1]] - keys, axis=-1).mean())
        except EditError:  # decodes to a non-finite motion
            return np.inf

    warm_settings = resampled(settings, frames)
    return (warm, True) if error(warm, warm_settings) <= error(noise, settings.without_detail()) else (noise, False)


BLEND_BAND = 6  # frames of targets either side of the transition that a warped blend's short run aims at


def blend_problem(settings: Settings, joints: np.ndarray, other: np.ndarray, window: int, seed: int) -> Problem:
    """joints (F, 22, 3) followed by other (F', 22, 3) placed where it ends, over a `window`-frame
    transition: the paper's blend, or with `task_warp_steps` its short run that `warp_seam` finishes. That
    run aims only at the BLEND_BAND target frames either side of the transition and changes only the latent
    frames near it (what the warp keeps of the result is the transition; the target holds the rest)."""
    task, target = tasks.blend(joints[None], other[None], window=window, seed=seed)
    if settings.edit.task_warp_steps <= 0:
        return task_problem(settings, task.criterion, task.stop, seed, lambda_decorr=task.cfg.lambda_decorr)
    lo, hi = _transition(task.observed[0])
    near = np.zeros(target.shape[1], bool)
    near[max(0, lo - BLEND_BAND):hi + BLEND_BAND] = True
    aim = tasks.dense_target(target, task.observed & near[None, :, None])
    problem = warp_problem(settings, aim + Jerk(weight=tasks.BLEND_JERK), aim, seed, task.cfg.lambda_decorr, False)
    return replace(problem, frame_mask=window_mask(target.shape[1], list(range(lo, hi)), BLEND_BAND + window))


def _transition(observed: np.ndarray) -> tuple[int, int]:
    """The frames [lo, hi) of a blend's transition: the frames of observed (F, 22) that hold no target."""
    outside = observed.any(axis=-1)
    return int(np.argmin(outside)), len(outside) - int(np.argmin(outside[::-1]))


# A warp (dno.motion.warp) takes a task run's result (the Motion it decoded, which the user saw) to the
# joints to commit (the result's own shape, the task's keys or targets exactly), their stop error (cm) and
# the farthest it moved a joint where the result's motion shows (cm). Called with preview=True for what a
# running task shows at every step, where a warp may be cheaper than the one it commits.
class Warped(NamedTuple):
    """What a task's warp makes of a run's result: the joints (F, 22, 3) to show, the task's error on them (cm),
    the warp's size (cm), and a note when the result is not what the task asks (else "")."""

    joints: np.ndarray
    objective_cm: float
    warp_cm: float
    note: str = ""


Warp = Callable[..., Warped]  # warp(result: Motion, preview: bool = False) -> Warped


def _rms_cm(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((np.asarray(a, np.float64) - b) ** 2, axis=-1))) * CM_PER_M)


def _largest_cm(offsets: np.ndarray) -> float:
    return float(np.linalg.norm(offsets, axis=-1).max(initial=0.0)) * CM_PER_M


def warp_keys(start: np.ndarray, end: np.ndarray, ramp: int) -> Warp:
    """An in-between's warp: the result moved onto poses start, end (22, 3) at its first and last frames,
    easing out over `ramp` frames (at most the motion's length) from each, a planted foot held where it
    stands (dno.motion.warp.planted_feet); the error is the worse key's RMS."""
    poses = np.stack([start, end]).astype(np.float32)

    def apply(result: Motion, preview: bool = False) -> Warped:
        keys = [0, result.frames - 1]
        offsets = warp.key_offsets(result.joints, keys, poses, min(ramp, result.frames - 1),
                                   warp.planted_feet(result.joints))
        joints = result.joints + offsets
        return Warped(joints, max(_rms_cm(joints[k], p) for k, p in zip(keys, poses, strict=True)),
                      _largest_cm(offsets))

    return apply


SMOOTHED_NOTE = ("the prior cannot make this motion (its result stayed much farther from it than smoothing does): "
                 "it was smoothed instead")


def warp_refine(observed: np.ndarray, keep: np.ndarray | None = None, gain: np.ndarray | None = None) -> Warp:
    """A refinement's warp: the result plus `tasks.refinement`'s smooth offsets back onto the observed joints
    (F, 22, 3) (dno.optim.offsets: the take's slow motion, not its noise, and no sliding foot), shown as
    gain (F,) · that + keep (F, 22, 3) if given; the error is the RMS to the observed joints, the warp's size
    the largest offset. A motion the prior cannot make comes back smoothed instead (dno.optim.offsets), with a
    note saying so. A preview shows the fit's start, the smoothed difference (the fit's 300 steps would cost
    several DNO steps at every step of the run)."""
    observed = np.asarray(observed, np.float32)
    fit, start = tasks.DEFAULT_OFFSETS, replace(tasks.DEFAULT_OFFSETS, steps=0)

    def apply(result: Motion, preview: bool = False) -> Warped:
        offsets, smoothed = solve_offsets(result.joints[None], observed[None], start if preview else fit)
        joints = result.joints + offsets[0]
        note = SMOOTHED_NOTE if smoothed[0] else ""
        shown = joints if gain is None else joints * np.asarray(gain, np.float32)[:, None, None]
        return Warped(shown if keep is None else shown + keep, _rms_cm(joints, observed), _largest_cm(offsets[0]), note)

    return apply


def warp_seam(joints: np.ndarray, other: np.ndarray, window: int) -> Warp:
    """A blend's warp: joints (F, 22, 3) then other (F', 22, 3) placed where it ends (`tasks.blend`'s
    target) exactly outside the `window`-frame transition, the result's motion inside it joined to both
    sides by a cubic displacement; the error is the RMS over the frames outside, the warp's size the
    largest displacement inside."""
    task, target = tasks.blend(joints[None], other[None], window=window, steps=1)
    outside = task.observed[0].any(axis=-1)  # (F + F',) frames the target holds
    (lo, hi), target = _transition(task.observed[0]), target[0]

    def apply(result: Motion, preview: bool = False) -> Warped:
        offsets = warp.seam_offsets(result.joints, target, lo, hi)
        blended = result.joints + offsets
        return Warped(blended, _rms_cm(blended[outside], target[outside]), _largest_cm(offsets[lo:hi]))

    return apply


def warped(settings: Settings, result: Motion, joints: np.ndarray) -> Settings:
    """The settings whose detail offsets make the latent `result` was decoded from (under `settings`)
    show joints (F, 22, 3) instead; the plain decode is the result minus the settings' detail, so no
    decode runs."""
    old = settings.detail.offsets if settings.detail is not None else 0.0
    return replace(settings, detail=Detail(np.asarray(joints, np.float32) - (result.joints - old)))


def blend_start(current: np.ndarray, appended: np.ndarray, seed: int) -> tuple[np.ndarray, bool]:
    """The start latent (F + F', 263) of a blend: the current motion's latent (F, 263) for its own frames
    (the first part starts where it is), then `appended` (F', 263: the other motion's `fit_start`, nearer
    its poses than noise) with the seed's noise mixed in as sqrt(1 - m²) z + m ε, m = tasks.WARM_MIX (seeds
    still give different alternatives); not warm (a blend has no point rows)."""
    m = tasks.WARM_MIX
    noise = random_latent(len(current) + len(appended), seed)[len(current):]
    mixed = np.sqrt(1 - m * m) * np.asarray(appended, np.float32) + m * noise
    return np.concatenate([np.asarray(current, np.float32), mixed.astype(np.float32)]), False


def complete_problem(settings: Settings, joints: np.ndarray, keep: tuple[int, ...], seed: int) -> Problem:
    """Dense targets on the joints `keep` of joints (F, 22, 3), every frame; the rest is the prior's."""
    observed = np.zeros((1, len(joints), NUM_JOINTS), bool)
    observed[:, :, list(keep)] = True
    target = tasks.dense_target(joints[None], observed)
    return task_problem(settings, target, target, seed)


def refine_problem(prior, settings: Settings, joints: np.ndarray, seed: int) -> Problem:
    """`tasks.refinement` on joints (F, 22, 3): dense targets on every joint, foot terms and Jerk, its first
    steps on the features of the smoothed joints (the run goes on from the lead's latent nearest the joints);
    the prior cleans up what they leave open (its smooth offsets are the task's warp, `warp_refine`)."""
    task = tasks.refinement(joints[None])
    problem = task_problem(settings, task.criterion, task.stop, seed)
    lead_steps = min(task.lead_steps, settings.edit.task_steps // 3)
    lead = tasks.feature_lead(prior, task.lead) if lead_steps else None
    return replace(problem, lead=lead, lead_steps=lead_steps, tol=0.0)


# λ_decorr of an import's fit. The paper's 1e3 keeps the fitted latent white, and costs the fit: median 4.92 cm
# through the 2-step chain and 5.48 through the student on 8 clips, against 4.07 and 4.03 without it; edits from the
# closer fits meet a path closer and keep more of the clip (assets/MODEL_CARD.md, thirteenth sitting).
FIT_DECORR = 0.0


def import_problem(prior, settings: Settings, joints: np.ndarray) -> Problem:
    """A dense DNO fit to every joint of joints (F, 22, 3), `EditConfig.fit_steps` steps, the first
    `fit_lead_steps` of them (at most a third) on the motion's features instead: a take that travels
    metres starts metres off, and joint targets alone pull its root there slowly (assets/MODEL_CARD.md).
    λ_decorr is FIT_DECORR."""
    cfg = settings.edit
    target = tasks.dense_target(joints[None], np.ones((1, len(joints), NUM_JOINTS), bool))
    lead_steps = min(cfg.fit_lead_steps, cfg.fit_steps // 3)
    lead = tasks.feature_lead(prior, joints[None]) if lead_steps else None
    dno_cfg = DNOConfig(steps=cfg.fit_steps, lr=0.05, warmup=min(10, cfg.fit_steps), ddim_steps=settings.ddim_steps,
                        lambda_decorr=FIT_DECORR)
    return Problem(target, target, (cfg.fit_tol_cm / 100.0) ** 2, cfg.fit_steps, dno_cfg, lead=lead,
                   lead_steps=lead_steps)


def random_latent(frames: int, seed: int) -> np.ndarray:
    """The seeded standard normal latent (F, 263) of a task or a generated motion."""
    return tasks.random_latent(1, frames, seed)[0].numpy()


def fit_start(prior, joints: np.ndarray, settings: Settings) -> np.ndarray:
    """The start latent (F, 263) of an import's fit: DDIM inversion of joints (F, 22, 3), a seeded standard
    normal latent or (through the student, if the prior has one) its encoder's latent, whichever decodes
    closest (with 1-2 DDIM steps the inversion is nearly zero, far from the prior's inputs)."""
    inverted = tasks.invert(prior, joints[None], settings.ddim_steps)[0].numpy()
    noise = random_latent(len(joints), 0)
    encoded = tasks.encode_student(prior, joints[None]) if settings.student else None
    starts = (inverted, noise) if encoded is None else (inverted, noise, encoded[0].numpy())

    def error(z: np.ndarray) -> float:
        try:
            return float(np.linalg.norm(decode(prior, z, settings).joints - joints, axis=-1).mean())
        except EditError:  # decodes to a non-finite motion
            return np.inf

    return min(starts, key=error)
