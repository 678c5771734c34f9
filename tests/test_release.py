"""The mouse release of a kinematic drag commits at once (editing.release): the step in flight is abandoned
between Jacobian rows (dno.optim.gauss_newton.Interrupted), the committed pose is the one shown for the
final target, and the drag is one history entry whose undo and redo are exact."""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import dataclass, field, fields, replace

import numpy as np
import pytest
import torch

from dno.optim.gauss_newton import Interrupted
from dno.optim.run import Run
from dno.prior.prior import Prior
from editing import EditConfig, Session, Settings
from editing import constraints as cons
from editing.problems import plan_edit, upsert
from editing.worker import Gate

F = 16
WRIST = 21  # right_wrist
ROW_S = 0.5  # s: one Jacobian row (a backward pass) of the slow prior
RELEASE_BOUND_S = 2.0  # a release commits this soon; a whole slow Gauss-Newton step takes several times longer


class _SlowBackward(torch.autograd.Function):
    """Identity whose backward pass sleeps `prior.row_s` (and tells that rows are being computed)."""

    @staticmethod
    def forward(ctx, joints, prior):
        ctx.prior = prior
        return joints.view_as(joints)

    @staticmethod
    def backward(ctx, grad):
        ctx.prior.in_rows.set()
        time.sleep(ctx.prior.row_s)
        return grad, None


@dataclass
class SlowRowsPrior(Prior):
    """The tiny prior whose every backward pass through the joints takes `row_s` (0: as fast as the tiny
    prior), as a Gauss-Newton Jacobian's rows take most of a step on the real prior."""

    row_s: float = 0.0
    in_rows: threading.Event = field(default_factory=threading.Event)

    @classmethod
    def of(cls, prior: Prior) -> SlowRowsPrior:
        return cls(**{f.name: getattr(prior, f.name) for f in fields(Prior)})

    def to_joints(self, x: torch.Tensor) -> torch.Tensor:
        joints = super().to_joints(x)
        return _SlowBackward.apply(joints, self) if self.row_s > 0 and joints.requires_grad else joints


def _session(prior, gate: Gate | None = None) -> Session:
    """A session whose drags run on and on (no tolerance, no settle): only a release ends them."""
    edit = EditConfig(max_steps=1000, tol_cm=0.0, settle_s=0.0, task_steps=3, fit_steps=3)
    return Session(prior, settings=Settings(ddim_steps=2, edit=edit), threads=1, gate=gate, autosave=False)


def _target(s: Session, frame: int, by: tuple[float, float, float]) -> tuple[float, ...]:
    return tuple(float(v) for v in s.motion.joints[frame, WRIST] + np.asarray(by, np.float32))


@pytest.mark.parametrize("threads", [1, 2])
def test_an_interrupted_step_leaves_the_run_as_it_was(tiny_prior, one_torch_thread, threads):
    """A stop() that turns true between Jacobian rows raises Interrupted; the run's counters, latent and
    shown motion are as before, and its next steps give the same bits as a run never interrupted."""
    s = _session(tiny_prior)
    try:
        s.generate(seed=1, frames=F)
        s.wait()
        entry = s.history.current
        c = cons.drag(WRIST, 8, _target(s, 8, (0.1, 0.2, 0.1)))
        settings = replace(entry.settings, edit=replace(s.settings.edit, gn_threads=threads))
        problem = plan_edit(settings, s.motion, entry.z, upsert(entry.constraints, c), c).problem
    finally:
        s.close()
    runs = [Run(tiny_prior, settings.decoding, entry.z, problem) for _ in range(2)]
    asked = itertools.count()
    with pytest.raises(Interrupted):
        runs[1].step(lambda: next(asked) >= 2)  # the Jacobian's third row
    assert (runs[1].steps, runs[1].left, runs[1].gn_left) == (0, problem.budget, problem.gn_iterations)
    assert runs[1].preview is None and np.array_equal(runs[1].shown_z, entry.z)
    for _ in range(2):
        for run in runs:
            run.step(lambda: False)
    assert runs[0].steps == runs[1].steps == 2
    assert np.array_equal(runs[0].shown_z, runs[1].shown_z)
    assert np.array_equal(runs[0].preview.joints, runs[1].preview.joints)


def test_a_release_during_a_slow_step_commits_the_shown_pose_at_once(tiny_prior, one_torch_thread):
    """The drag's first Gauss-Newton step computes a Jacobian of 15 rows of 0.5 s; the release comes while
    its rows run and commits within RELEASE_BOUND_S (the step alone takes 3.75 s), the pose shown."""
    prior = SlowRowsPrior.of(tiny_prior)
    s = _session(prior)
    try:
        s.generate(seed=1, frames=F)
        s.wait()
        before = np.array(s.motion.joints)
        prior.row_s = ROW_S
        s.drag("right_wrist", 8, _target(s, 8, (0.1, 0.25, 0.1)), hold=(6, 10))  # 15 rows: 3.75 s on 2 threads
        assert prior.in_rows.wait(60), "the drag's run never computed a Jacobian"
        shown = np.array(s.snapshot().shown.joints)
        t0 = time.perf_counter()
        s.release("right_wrist", 8)
        s.wait(60)
        took = time.perf_counter() - t0
        prior.row_s = 0.0
        assert s.history.labels()[1:] == ["drag right_wrist @ 8"]
        assert s.history.current.info["reason"] == "released"
        assert took < RELEASE_BOUND_S, f"the release committed {took:.2f} s after the mouse-up"
        assert np.abs(s.motion.joints - shown).max() < 1e-5  # metres: what was shown is what is kept
        assert np.abs(before[:, 0] - s.motion.joints[:, 0]).max() < 1e-5  # the pelvis stays
    finally:
        prior.row_s = 0.0
        s.close()


def test_a_release_commits_the_pose_shown_for_a_target_no_step_has_seen(tiny_prior, one_torch_thread):
    """Gated: two steps on the first target, then the last target and the release: the commit comes with no
    step on the last target, equals the pose shown for it (the run's newest result with the limb at the
    target), is one history entry, and undo / redo give back the motions before and after exactly."""
    s = _session(tiny_prior, Gate())
    try:
        s.generate(seed=1, frames=F)
        Gate.allow(s.gate, 1, s._worker.idle)
        before = np.array(s.motion.joints)
        s.grab("right_wrist", 8)
        s.drag("right_wrist", 8, _target(s, 8, (0.05, 0.15, 0.05)))
        Gate.allow(s.gate, 4, s._worker.idle)  # grab, start the drag, two steps
        assert s.snapshot().busy and s.snapshot().step == 2 and s.snapshot().result is not None
        s.drag("right_wrist", 8, _target(s, 8, (0.1, 0.25, 0.0)))
        shown = np.array(s.snapshot().shown.joints)  # what the viewport draws for the last target
        s.release("right_wrist", 8)
        Gate.allow(s.gate, 2, s._worker.idle)  # the last target and the release: no step between
        assert not s.snapshot().busy
        assert s.history.labels()[1:] == ["drag right_wrist @ 8"]
        assert s.history.current.info["reason"] == "released" and s.history.current.info["steps"] == 2
        assert np.abs(s.motion.joints - shown).max() < 1e-5
        after = np.array(s.motion.joints)
        s.undo()
        Gate.allow(s.gate, 1, s._worker.idle)
        assert np.array_equal(s.motion.joints, before)
        s.redo()
        Gate.allow(s.gate, 1, s._worker.idle)
        assert np.array_equal(s.motion.joints, after)
    finally:
        s.close()


def test_a_plain_prior_drag_runs_on_after_the_release(tiny_prior, one_torch_thread):
    """Without the kinematic pose (kinematic=False) the prior's run is what is shown: the release neither
    commits it nor abandons its steps; it commits when it ends (here: its step budget)."""
    s = _session(tiny_prior, Gate())
    try:
        s.configure(kinematic=False, max_steps=4)
        s.generate(seed=1, frames=F)
        Gate.allow(s.gate, 1, s._worker.idle)
        s.grab("right_wrist", 8)
        s.drag("right_wrist", 8, _target(s, 8, (0.05, 0.15, 0.05)))
        Gate.allow(s.gate, 3, s._worker.idle)  # grab, start, one step
        s.release("right_wrist", 8)
        Gate.allow(s.gate, 2, s._worker.idle)  # the release, one more step
        assert s.snapshot().busy and s.snapshot().step == 2 and s.history.labels()[1:] == []
        s.gate.open()
        s.wait(60)
        assert s.history.labels()[1:] == ["drag right_wrist @ 8"]
        assert s.history.current.info["reason"] == "steps" and s.history.current.info["steps"] == 4
    finally:
        s.close()


def test_a_hurry_that_comes_after_its_release_costs_the_next_run_one_step_at_most(tiny_prior, one_torch_thread):
    """Session.release queues the release, then hurries: if the worker ran the release and a new drag of the
    same handle before the hurry landed, that new run loses one step, and goes on stepping."""
    s = _session(tiny_prior, Gate())
    try:
        s.generate(seed=1, frames=F)
        Gate.allow(s.gate, 1, s._worker.idle)
        s.drag("right_wrist", 8, _target(s, 8, (0.05, 0.15, 0.05)))
        Gate.allow(s.gate, 2, s._worker.idle)  # start, one step
        s._doc.hurry(cons.drag_id(WRIST, 8))  # as if its release had run already
        Gate.allow(s.gate, 4, s._worker.idle)  # the step abandoned once, then three steps
        assert s.snapshot().busy and s.snapshot().step == 4
    finally:
        s.close()
