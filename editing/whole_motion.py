"""The whole-motion commands of `editing.document.Document`: generate, in-between, blend, complete,
refine, import and load a latent. Each makes a new history entry from a fresh or given latent and
runs to the end before the next command is taken. A task run for several seeds (`seeds`) runs
them one after another and commits once: one entry whose alternatives are the seeds' results.
In-between and blend end with a motion warp (editing.problems.Warp) of each run's result: the keys
or targets met exactly, committed as detail offsets of the run's latent (as imports keep theirs)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from dno.optim.run import Problem
from editing import problems
from editing.constraints import Constraint
from editing.history import Alternative
from editing.motion import EditConfig, EditError, Motion, Settings
from editing.problems import Warp, refused


@dataclass(eq=False)
class TaskSeries:
    """A task run for several seeds: what each run needs, and the results of those done so far."""

    label: str
    frames: int
    problem_of: Callable[[int, bool], Problem]  # the task's problem for a seed, from a warm start or not
    constraints: tuple[Constraint, ...]
    settings: Settings
    seeds: tuple[int, ...]
    start_of: Callable[[int], tuple[np.ndarray, bool]] | None = None  # (start latent, warm) of a seed; None: noise
    warp: Warp | None = None  # what each result is warped to before it is kept (None: the result as it is)
    warm_settings: Settings | None = None  # the settings of a warm start's run (None: `settings`)
    done: list[Alternative] = field(default_factory=list)

    def label_of(self, k: int) -> str:
        """The k-th run's label: the task's, and which seed when there are several."""
        n = len(self.seeds)
        return self.label if n == 1 else f"{self.label}, seed {self.seeds[k]} ({k + 1} of {n})"


def series_label(label: str, k: int, n: int) -> str:
    return label if n == 1 else f"{label} ({k + 1} of {n})"


class WholeMotionCommands:
    """Commands of a `Document` that replace the whole motion (a mixin: it uses Document's state)."""

    def _check_length(self, frames: int) -> None:
        limit = self.prior.model.cfg.max_frames
        if not 2 <= frames <= limit:
            raise EditError(f"a motion must have 2..{limit} frames for this prior, got {frames}; "
                            f"pick a shorter length or trim the motion")

    def _task_base(self, frames: int | None = None) -> tuple[Motion, Settings]:
        """Validate a task on the current motion, settle, and return (motion, settings) it starts from."""
        self._enter()
        if frames is not None:
            self._check_length(frames)
        else:
            self._pending()
        self._settle()
        motion, _, _, settings = self._working()
        return motion, settings

    def _run_task(self, epoch: int, label: str, frames: int, problem_of: Callable[[int, bool], Problem],
                  constraints: tuple[Constraint, ...], settings: Settings, seeds: tuple[int, ...],
                  start_of: Callable[[int], tuple[np.ndarray, bool]] | None = None, warp: Warp | None = None,
                  warm: bool = False) -> None:
        """A new motion per seed, from the seed's noise or `start_of(seed)`: no imported detail (the
        task's targets hold what the user sees), except that a warm start (`warm` allows it) edits the
        motion the user sees, its detail included; each result then warped by `warp`, if given."""
        series = TaskSeries(label, frames, problem_of, constraints, settings.without_detail(), tuple(seeds),
                            start_of=start_of, warp=warp, warm_settings=settings if warm else None)
        self._start_seed(epoch, series)

    def _start_seed(self, epoch: int, series: TaskSeries) -> None:
        k = len(series.done)
        seed = series.seeds[k]
        z0, warm = (problems.random_latent(series.frames, seed), False) if series.start_of is None \
            else series.start_of(seed)
        settings = series.warm_settings if warm and series.warm_settings is not None else series.settings
        self._start("task", None, series.label_of(k), z0, series.problem_of(seed, warm), series.constraints,
                    settings, seed, epoch, series=series)

    def _seed_done(self, a, info: dict) -> None:
        """A series' run (`a`, the finished Active) ended: start the next seed, or commit them all as one entry."""
        series = a.series
        settings, info = self._warped(a, info)
        series.done.append(Alternative(a.run.shown_z, a.seed, a.label, info, settings.detail))
        if len(series.done) < len(series.seeds):
            self._start_seed(a.epoch, series)
            return
        last, alternatives = series.done[-1], tuple(series.done) if len(series.done) > 1 else ()
        self._commit(last.z, a.constraints, replace(series.settings, detail=last.detail), last.label, last.seed,
                     last.info, alternatives=alternatives)

    @staticmethod
    def _warped_preview(a) -> Motion | None:
        """What a running task shows: its run's newest result warped as its commit will be (None without a warp)."""
        warp, result = a.series.warp if a.series is not None else None, a.run.preview
        return None if warp is None or result is None else Motion(warp(result, preview=True)[0], result.features)

    @staticmethod
    def _warped(a, info: dict) -> tuple[Settings, dict]:
        """The settings that show the finished run `a`'s result warped by its series' warp, and its info
        with the objective measured on what they show (the run's own as run_objective_cm) and the farthest
        the warp moved a joint where the result shows (warp_cm); without a warp, the run's."""
        warp, result = a.series.warp, a.run.preview
        if warp is None or result is None:
            return a.settings, info
        w = warp(result)
        info = {**info, "run_objective_cm": info.get("objective_cm"), "objective_cm": round(w.objective_cm, 4),
                "warp_cm": round(w.warp_cm, 2)}
        return problems.warped(a.settings, result, w.joints), {**info, "note": w.note} if w.note else info

    @staticmethod
    def _seeds(seed: int, count: int) -> tuple[int, ...]:
        if not 1 <= count <= 32:
            raise EditError(f"a task runs for 1 to 32 seeds, not {count}")
        return tuple(range(seed, seed + count))

    def generate(self, epoch: int, seed: int, frames: int, settings: Settings, count: int = 1) -> None:
        """A fresh motion from the prior: the seeded latent, decoded (no optimisation); for `count`
        consecutive seeds, one entry with the others as alternatives."""
        self._enter()
        seeds = self._seeds(seed, count)
        self._check_length(frames)
        try:
            self.prior.label(settings.content, settings.style)
        except ValueError as e:
            raise EditError(str(e)) from e
        self._settle()
        settings = settings.without_detail()
        name = " ".join(x for x in (settings.content, settings.style) if x) or "motion"
        made = tuple(Alternative(problems.random_latent(frames, s), s,
                                 series_label(f"generate {name} (seed {s}, {frames} frames)", k, len(seeds)),
                                 {"reason": "sampled"}) for k, s in enumerate(seeds))
        last = made[-1]
        self._commit(last.z, (), settings, last.label, last.seed, last.info, alternatives=made if len(made) > 1 else ())

    def inbetween(self, epoch: int, start: np.ndarray | None, end: np.ndarray | None, frames: int | None, seed: int,
                  edit: EditConfig, count: int = 1) -> None:
        """A new motion through keyframe poses at its first and last frames (defaults: the current
        motion's). The start pose must be in the prior's placement: pelvis over the origin, facing +Z."""
        self._enter()
        seeds = self._seeds(seed, count)
        frames = frames or self._pending()[0].frames
        motion, settings = self._task_base(frames)
        start = motion.joints[0] if start is None else np.asarray(start, np.float32)
        end = motion.joints[-1] if end is None else np.asarray(end, np.float32)
        settings = problems.resampled(replace(settings, edit=edit), frames)  # a warm start's detail, retimed
        _, keys = problems.inbetween_problem(settings, start, end, frames, seed)
        current = self._working()[1]
        warp = problems.warp_keys(start, end, edit.warp_ramp) if edit.task_warp_steps > 0 else None
        self._run_task(epoch, f"in-between ({frames} frames)", frames,
                       lambda s, warm: problems.inbetween_problem(settings, start, end, frames, s, warm)[0], keys,
                       settings, seeds,
                       lambda s: problems.inbetween_start(self.prior, settings, current, start, end, frames, s),
                       warp, warm=True)

    def blend(self, epoch: int, other: np.ndarray | Callable[[], np.ndarray], window: int, seed: int,
              edit: EditConfig, count: int = 1) -> None:
        """The current motion, then `other` (F', 22, 3; or what reading it gives) placed where it ends,
        with a `window`-frame transition."""
        self._enter()
        seeds = self._seeds(seed, count)
        other = other() if callable(other) else other
        motion, settings = self._task_base(self._pending()[0].frames + len(other))
        settings = replace(settings, edit=edit)
        current = self._working()[1]
        with refused():
            appended = problems.fit_start(self.prior, np.asarray(other, np.float32), settings.without_detail())
        warp = problems.warp_seam(motion.joints, other, window) if edit.task_warp_steps > 0 else None
        self._run_task(epoch, f"blend (+{len(other)} frames)", motion.frames + len(other),
                       lambda s, _: problems.blend_problem(settings, motion.joints, other, window, s), (), settings,
                       seeds, lambda s: problems.blend_start(current, appended, s), warp)

    def complete(self, epoch: int, joints: tuple[int, ...], seed: int, edit: EditConfig, count: int = 1) -> None:
        """A new motion that keeps only the chosen joints (every frame) of the current one."""
        seeds = self._seeds(seed, count)
        motion, settings = self._task_base()
        settings = replace(settings, edit=edit)
        self._run_task(epoch, f"complete from {len(joints)} joints", motion.frames,
                       lambda s, _: problems.complete_problem(settings, motion.joints, joints, s), (), settings, seeds)

    def refine(self, epoch: int, seed: int, edit: EditConfig, count: int = 1, joints: np.ndarray | None = None,
               keep: np.ndarray | None = None, gain: np.ndarray | None = None, label: str = "refine") -> None:
        """Re-derive the current motion from a fresh latent with dense targets on every joint, foot terms and
        Jerk (the paper's motion refinement, for noisy imports), then smooth offsets back onto it
        (`tasks.refinement`'s configuration). joints (F, 22, 3): refine these instead of the current motion
        (same length); each result R then shows as gain · R + keep (gain (F,), keep (F, 22, 3): a take's
        window adds its share of the take's refine to what it shows, editing.take_refine)."""
        seeds = self._seeds(seed, count)
        motion, settings = self._task_base()
        observed = motion.joints if joints is None else np.asarray(joints, np.float32)
        if observed.shape != motion.joints.shape:
            raise EditError(f"refine: the joints to refine are {observed.shape}, the motion is {motion.joints.shape}")
        settings = replace(settings, edit=edit)
        problem_of = lambda s, _: problems.refine_problem(self.prior, settings, observed, s)  # noqa: E731
        warp = problems.warp_refine(observed, keep, gain)
        self._run_task(epoch, label, motion.frames, problem_of, (), settings, seeds, warp=warp)

    def import_joints(self, epoch: int, joints: np.ndarray | Callable[[], np.ndarray], label: str,
                      settings: Settings) -> None:
        """Motion (joints (F, 22, 3), or what reading it gives) → latent: a start latent, then a dense DNO
        fit (streamed, cancellable) to every joint."""
        self._enter()
        joints = joints() if callable(joints) else joints
        self._check_length(len(joints))
        self._settle()
        settings = replace(settings, content=None, style=None, detail=None)  # imports are unlabelled motions
        with refused():
            z0 = problems.fit_start(self.prior, joints, settings)
        if settings.edit.fit_steps == 0:
            if settings.edit.keep_detail:
                settings = problems.with_detail(self.prior, z0, settings, joints)
            self._commit(z0, (), settings, label, 0, {"reason": "inverted"})
            return
        problem = problems.import_problem(self.prior, settings, joints)
        self._start("import", None, label, z0, problem, (), settings, 0, epoch, goal=np.asarray(joints, np.float32))

    def load_latent(self, epoch: int, z: np.ndarray, label: str, settings: Settings) -> None:
        """Make latent z (F, 263) the current motion (a new entry)."""
        self._enter()
        self._settle()
        self._commit(z, (), settings, label)

