"""The whole-motion commands of `editing.document.Document`: generate, in-between, blend, complete,
refine, import and load a latent. Each makes a new history entry from a fresh or given latent and
runs to the end before the next command is taken."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from dno.optim.run import Problem
from editing import problems
from editing.constraints import Constraint
from editing.motion import EditConfig, EditError, Motion, Settings
from editing.problems import refused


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

    def _run_task(self, epoch: int, label: str, frames: int, problem: Problem, constraints: tuple[Constraint, ...],
                  settings: Settings, seed: int) -> None:
        """A new motion from a fresh latent: no imported detail (the task's targets hold what the user sees)."""
        settings = settings.without_detail()
        self._start("task", None, label, problems.random_latent(frames, seed), problem, constraints, settings, seed,
                    epoch)

    def generate(self, epoch: int, seed: int, frames: int, settings: Settings) -> None:
        """A fresh motion from the prior: the seeded latent, decoded (no optimisation)."""
        self._enter()
        self._check_length(frames)
        try:
            self.prior.label(settings.content, settings.style)
        except ValueError as e:
            raise EditError(str(e)) from e
        self._settle()
        settings = settings.without_detail()
        name = " ".join(x for x in (settings.content, settings.style) if x) or "motion"
        self._commit(problems.random_latent(frames, seed), (), settings,
                     f"generate {name} (seed {seed}, {frames} frames)", seed, {"reason": "sampled"})

    def inbetween(self, epoch: int, start: np.ndarray | None, end: np.ndarray | None, frames: int | None, seed: int,
                  edit: EditConfig) -> None:
        """A new motion through keyframe poses at its first and last frames (defaults: the current
        motion's). The start pose must be in the prior's placement: pelvis over the origin, facing +Z."""
        self._enter()
        frames = frames or self._pending()[0].frames
        motion, settings = self._task_base(frames)
        start = motion.joints[0] if start is None else np.asarray(start, np.float32)
        end = motion.joints[-1] if end is None else np.asarray(end, np.float32)
        settings = replace(settings, edit=edit)
        problem, keys = problems.inbetween_problem(settings, start, end, frames, seed)
        self._run_task(epoch, f"in-between ({frames} frames)", frames, problem, keys, settings, seed)

    def blend(self, epoch: int, other: np.ndarray | Callable[[], np.ndarray], window: int, seed: int,
              edit: EditConfig) -> None:
        """The current motion, then `other` (F', 22, 3; or what reading it gives) placed where it ends,
        with a `window`-frame transition."""
        self._enter()
        other = other() if callable(other) else other
        motion, settings = self._task_base(self._pending()[0].frames + len(other))
        settings = replace(settings, edit=edit)
        problem = problems.blend_problem(settings, motion.joints, other, window, seed)
        self._run_task(epoch, f"blend (+{len(other)} frames)", motion.frames + len(other), problem, (), settings, seed)

    def complete(self, epoch: int, joints: tuple[int, ...], seed: int, edit: EditConfig) -> None:
        """A new motion that keeps only the chosen joints (every frame) of the current one."""
        motion, settings = self._task_base()
        settings = replace(settings, edit=edit)
        problem = problems.complete_problem(settings, motion.joints, joints, seed)
        self._run_task(epoch, f"complete from {len(joints)} joints", motion.frames, problem, (), settings, seed)

    def refine(self, epoch: int, seed: int, edit: EditConfig) -> None:
        """Re-derive the current motion from a fresh latent with dense targets on every joint (the
        paper's motion refinement, for noisy imports)."""
        motion, settings = self._task_base()
        settings = replace(settings, edit=edit)
        self._run_task(epoch, "refine", motion.frames, problems.refine_problem(settings, motion.joints, seed), (),
                       settings, seed)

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
        self._start("import", None, label, z0, problems.import_problem(settings, joints), (), settings, 0, epoch,
                    goal=np.asarray(joints, np.float32))

    def load_latent(self, epoch: int, z: np.ndarray, label: str, settings: Settings) -> None:
        """Make latent z (F, 263) the current motion (a new entry)."""
        self._enter()
        self._settle()
        self._commit(z, (), settings, label)

