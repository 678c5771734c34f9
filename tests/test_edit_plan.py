"""The editor's problems in dno's terms (editing.problems, dno.optim.rows) and Session.configure."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dno.optim.criteria import RootPath
from dno.optim.rows import edit_rows, point_rows
from editing import EditError, Settings
from editing import constraints as cons
from editing.problems import decode, plan_edit

F = 40


def test_a_root_path_has_one_row_per_frame_and_ground_axis_in_its_own_order():
    path = cons.root_path([30, 10], [(0.5, -0.25), (0.125, 2.0)]).stop_criterion(F)
    assert isinstance(path, RootPath)
    rows = point_rows(path)
    assert rows.frames.tolist() == [30, 30, 10, 10] and rows.joints.tolist() == [0, 0, 0, 0]
    assert rows.axes.tolist() == [0, 2, 0, 2] and rows.targets.tolist() == [0.5, -0.25, 0.125, 2.0]
    assert point_rows(cons.obstacle(1, (0.0, 0.0), 0.5).stop_criterion(F)) is None


def test_edit_rows_refuse_too_many_rows_and_put_the_anchors_last():
    ref = np.arange(F * 22 * 3, dtype=np.float32).reshape(F, 22, 3)
    drag = cons.drag(21, 10, (0.1, 1.2, 0.3)).stop_criterion(F)
    res = edit_rows([drag], ref, [10])
    held = list(zip(res.frames[3:].tolist(), res.axes[3:].tolist(), strict=True))
    assert held == [(31, 0), (31, 2), (39, 0), (39, 2)] and res.anchors == 4  # 21 frames after the edit, the last
    np.testing.assert_array_equal(res.targets[3:], ref[[31, 31, 39, 39], 0, [0, 2, 0, 2]])
    assert len(edit_rows([drag], ref, [10], anchors=False)) == 3
    long_pin = cons.pin(21, (0, 9), ref).stop_criterion(F)  # 30 rows
    assert edit_rows([drag, long_pin], ref, [10]) is None


def test_a_moved_drag_rebuilds_only_its_own_terms(tiny_prior):
    settings = Settings(ddim_steps=2)
    z = np.random.default_rng(0).normal(size=(F, 263)).astype(np.float32)
    motion = decode(tiny_prior, z, settings)
    pin = cons.pin(0, (2, 3), motion.joints)
    drag = cons.drag(21, 20, tuple(motion.joints[20, 21] + 0.1))
    plan = plan_edit(settings, motion, z, (pin, drag), drag)
    moved = cons.drag(21, 20, tuple(motion.joints[20, 21] + 0.2))
    after = plan.retarget(moved, moved.terms(F))
    assert after.content is plan.content and after.terms[pin.id] is plan.terms[pin.id]  # kept, not rebuilt
    assert after.constraints == (pin, moved) and after.problem.frame_mask is not None
    np.testing.assert_allclose(after.problem.residuals.targets[:3], np.asarray(moved.get("to"), np.float32))
    fresh = plan_edit(settings, motion, z, (pin, moved), moved).problem
    joints = np.asarray(motion.joints)[None] + 0.05
    j = torch.from_numpy(joints)
    assert float(after.problem.criterion.loss(j, None)) == pytest.approx(float(fresh.criterion.loss(j, None)))
    assert float(after.problem.stop.loss(j, None)) == pytest.approx(float(fresh.stop.loss(j, None)))
    np.testing.assert_array_equal(after.problem.residuals.targets, fresh.residuals.targets)
    held = cons.drag(21, 20, tuple(motion.joints[20, 21]), hold=(18, 22))  # other frames: a full rebuild
    assert plan.retarget(held, held.terms(F)).content is not plan.content


def test_configure_takes_edit_and_decoding_fields_and_settings_are_read_only(tiny_session):
    s = tiny_session()
    s.configure(ddim_steps=3, guidance=1.5, max_steps=7)
    assert (s.settings.ddim_steps, s.settings.guidance, s.settings.edit.max_steps) == (3, 1.5, 7)
    with pytest.raises(EditError, match="unknown setting bogus"):
        s.configure(bogus=1)
    with pytest.raises(EditError, match="ddim_steps"):
        s.configure(ddim_steps=0)
    with pytest.raises(AttributeError):
        s.settings = Settings()
    assert s.settings.ddim_steps == 3
