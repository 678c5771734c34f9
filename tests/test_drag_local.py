"""Kinematic drags through the session on the tiny prior: the joint is at the target at once and after
the commit, the body outside the dragged limb stays, an unreachable target is projected with a note,
and Gauss-Newton rows that hold a joint keep it."""

import numpy as np
import torch

from dno.evaluation.locality import drag_figures, limb_chain
from dno.motion.reach import limb
from dno.motion.skeleton import JOINT_NAMES
from dno.optim.gauss_newton import Residuals, solve_points
from editing.drags import OUT_OF_REACH, STEPS_RAN_OUT

WRIST = JOINT_NAMES.index("right_wrist")


def _start(tiny_session):
    s = tiny_session()
    s.generate(seed=0, frames=40)
    s.wait()
    return s, np.array(s.motion.joints)


def test_the_preview_is_at_the_target_before_any_step_and_the_commit_keeps_the_body(tiny_session):
    s, before = _start(tiny_session)
    frame = 20
    shoulder = before[frame, limb(WRIST).root]
    target = before[frame, WRIST] + 0.3 * (shoulder - before[frame, WRIST]) + np.array([0.0, 0.05, 0.03])
    s.drag("right_wrist", frame, tuple(target))
    shown = s.snapshot().shown.joints  # published on this thread, before the worker has stepped
    assert np.linalg.norm(shown[frame, WRIST] - target) < 0.01
    s.wait()
    after = s.motion.joints
    figures = drag_figures(before, after, WRIST, frame, frame, target)
    assert figures["objective_cm"] < 1.0
    assert figures["pose_cm"]["p95"] < 0.1 and figures["planted_foot_cm"] < 0.1
    assert s.history.current.info["projected"] is False
    outside = [j for j in range(len(JOINT_NAMES)) if j not in limb_chain(WRIST)]
    np.testing.assert_allclose(after[:, outside], before[:, outside], atol=1e-4)


def test_an_unreachable_target_is_projected_onto_the_reach_and_says_so(tiny_session):
    s, before = _start(tiny_session)
    frame = 20
    target = before[frame, WRIST] + np.array([-1.2, 0.0, -1.6])  # 2 m away
    s.drag("right_wrist", frame, tuple(target))
    s.wait()
    info = s.history.current.info
    assert info["projected"] is True and info["note"] == OUT_OF_REACH
    (c,) = [c for c in s.history.current.constraints if c.kind == "drag"]
    root = before[frame, limb(WRIST).root]
    assert np.linalg.norm(np.asarray(c.get("to")) - root) < 1.0  # the projected target (the body leans), not 2 m
    assert np.linalg.norm(s.motion.joints[frame, WRIST] - np.asarray(c.get("to"))) < 0.01


def test_gauss_newton_rows_that_hold_a_joint_keep_it(tiny_prior):
    """Rows on the wrist's target and on the pelvis where it is: the wrist moves, the pelvis stays."""
    z = torch.randn(1, 40, 263, generator=torch.Generator().manual_seed(0))

    def joints_of(zz):
        from dno.prior.diffusion import ddim_sample, ddim_timesteps
        return tiny_prior.to_joints(ddim_sample(tiny_prior.model, zz, ddim_timesteps(2)))

    with torch.no_grad():
        j0 = joints_of(z)[0].numpy()
    frame = 20
    goal = j0[frame, WRIST] + np.array([0.0, 0.1, 0.0])
    rows = Residuals(np.array([frame] * 6), np.array([WRIST] * 3 + [0] * 3), np.tile(np.arange(3), 2),
                     np.concatenate([goal, j0[frame, 0]]).astype(np.float32))
    fit = solve_points(joints_of, z, rows, iterations=8)
    with torch.no_grad():
        j1 = joints_of(fit.z)[0].numpy()
    assert np.linalg.norm(j1[frame, WRIST] - goal) < np.linalg.norm(j0[frame, WRIST] - goal) * 0.5
    assert np.linalg.norm(j1[frame, 0] - j0[frame, 0]) < 0.02


def test_a_run_that_ends_above_its_tolerance_says_why(tiny_session):
    """The tiny sessions' runs have tolerance 0 and 3 steps: a path misses and says its steps ran out;
    with an obstacle on, the note names both constraints."""
    s, before = _start(tiny_session)
    s.set_root_path([20], [tuple(before[20, 0, [0, 2]] + 0.3)])
    s.wait()
    assert s.history.current.info["note"] == STEPS_RAN_OUT
    s.add_obstacle(tuple(before[10, 0, [0, 2]]), 0.3)
    s.wait()
    s.set_root_path([20], [tuple(before[20, 0, [0, 2]] + 0.4)])
    s.wait()
    note = s.history.current.info["note"]
    assert note.startswith("two constraints pull against each other: root path") and "obstacle" in note
