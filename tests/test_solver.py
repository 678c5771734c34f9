"""The latent Gauss-Newton pieces (dno.optim.gauss_newton) and the edit rows (dno.optim.rows), on exact cases."""

from __future__ import annotations

import numpy as np
import torch

from dno.optim.gauss_newton import Residuals, broyden, jacobian, keyframe_rows, lm_step, reach_limited, solve_points
from dno.optim.rows import edit_rows, point_rows
from editing import constraints as cons


def _res(frames, joints, axes, anchors=0) -> Residuals:
    n = len(frames)
    return Residuals(np.array(frames), np.array(joints), np.array(axes), np.zeros(n, np.float32), anchors)


def test_reach_limited_scales_the_points_so_none_moves_further_than_the_reach():
    # a wrist 0.3 m off (x, y, z rows) and a pelvis anchor 0.5 m off (x, z rows)
    res = _res([40, 40, 40, 70, 70], [21, 21, 21, 0, 0], [0, 1, 2, 0, 2], anchors=2)
    r = torch.tensor([0.0, 0.3, 0.0, 0.5, 0.0], dtype=torch.float64)
    out = reach_limited(r, res, 0.1)
    np.testing.assert_allclose(out.numpy(), [0.0, 0.1, 0.0, 0.5, 0.0])  # the anchor rows are left alone
    assert reach_limited(r, res, 0.0) is r  # reach 0: the whole way at once
    near = torch.tensor([0.03, 0.04, 0.0, 0.5, 0.0], dtype=torch.float64)  # 5 cm: within reach
    np.testing.assert_array_equal(reach_limited(near, res, 0.1).numpy(), near.numpy())


def test_reach_limited_measures_a_point_over_its_own_axes_also_for_two_axis_path_rows():
    # a root path: (x, z) rows at frames 10 and 20; the point at frame 20 is 0.5 m off, at 10 0.1 m
    res = _res([10, 10, 20, 20], [0, 0, 0, 0], [0, 2, 0, 2])
    r = torch.tensor([0.06, 0.08, 0.3, 0.4], dtype=torch.float64)
    out = reach_limited(r, res, 0.25)
    np.testing.assert_allclose(out.numpy(), r.numpy() * 0.5)  # scaled by reach / worst = 0.25 / 0.5


def test_broyden_update_satisfies_the_secant_condition_and_changes_only_along_the_step():
    g = torch.Generator().manual_seed(0)
    jac = torch.randn(4, 10, generator=g, dtype=torch.float64)
    dz = torch.randn(10, generator=g, dtype=torch.float64)
    dr = torch.randn(4, generator=g, dtype=torch.float64)
    new = broyden(jac, dz, dr)
    torch.testing.assert_close(new @ dz, dr)
    ortho = torch.randn(10, generator=g, dtype=torch.float64)
    ortho = ortho - (ortho @ dz) / (dz @ dz) * dz
    torch.testing.assert_close(new @ ortho, jac @ ortho)  # directions orthogonal to the step are kept
    assert broyden(jac, torch.zeros(10, dtype=torch.float64), dr) is jac


def test_lm_step_solves_a_linear_problem_in_one_step_and_respects_the_trust_region():
    g = torch.Generator().manual_seed(1)
    jac = torch.randn(3, 8, generator=g, dtype=torch.float64)
    r = torch.tensor([0.1, -0.2, 0.05], dtype=torch.float64)
    dz = lm_step(jac, r, z_norm=100.0, damping=1e-9)
    torch.testing.assert_close(jac @ dz + r, torch.zeros(3, dtype=torch.float64), atol=1e-7, rtol=0)
    capped = lm_step(jac, r * 1e3, z_norm=1.0, damping=1e-9, max_step=0.1)
    assert abs(float(capped.norm()) - 0.1) < 1e-9
    assert float(lm_step(torch.zeros(3, 8, dtype=torch.float64), r, 1.0).abs().max()) == 0.0


def test_jacobian_matches_finite_differences_and_the_mask_zeroes_frozen_frames():
    w = torch.randn(5, 22 * 3, generator=torch.Generator().manual_seed(2)) * 0.1

    def joints_of(z):  # (1, 4, 5) → (1, 4, 22, 3), a smooth nonlinear map
        return torch.tanh(z @ w).view(1, 4, 22, 3)

    z = torch.randn(1, 4, 5, generator=torch.Generator().manual_seed(3), dtype=torch.float32)
    res = _res([1, 1, 3], [21, 21, 0], [0, 1, 2])
    jac, r = jacobian(joints_of, z, res)
    eps = 1e-3
    for k in range(20):
        e = torch.zeros(20)
        e[k] = eps
        hi = res.of(joints_of(z + e.view(1, 4, 5)))[0].double()
        lo = res.of(joints_of(z - e.view(1, 4, 5)))[0].double()
        np.testing.assert_allclose(jac[:, k].numpy(), ((hi - lo) / (2 * eps)).numpy(), atol=2e-4)
    mask = torch.tensor([0.0, 1.0, 0.0, 1.0]).view(1, 4, 1)
    jm, _ = jacobian(joints_of, z, res, mask)
    assert float(jm.view(3, 4, 5)[:, [0, 2]].abs().max()) == 0.0
    jt, rt = jacobian(joints_of, z, res, mask, threads=2)  # rows on two threads: the same values
    assert torch.equal(jt, jm) and torch.equal(rt, r)


def test_a_drag_gets_point_rows_and_pelvis_anchors_outside_the_edit():
    c = cons.drag(21, 40, (0.1, 1.2, 0.3)).stop_criterion(120)
    rows = point_rows(c)
    assert list(zip(rows.frames.tolist(), rows.joints.tolist(), rows.axes.tolist(), strict=True)) == \
        [(40, 21, 0), (40, 21, 1), (40, 21, 2)]
    np.testing.assert_array_equal(rows.targets, np.array([0.1, 1.2, 0.3], np.float32))
    ref = np.zeros((120, 22, 3), np.float32)
    res = edit_rows([c], ref, [40])
    assert res is not None and len(res) - res.anchors == 3
    assert sorted(set(res.frames[3:].tolist())) == [19, 61, 119]  # 21 frames either side, and the last


def test_keyframe_rows_cover_every_joint_and_axis_of_each_pose():
    poses = np.arange(2 * 22 * 3, dtype=np.float32).reshape(2, 22, 3)
    rows = keyframe_rows(np.array([0, 9]), poses)
    assert len(rows) == 132
    joints = torch.zeros(1, 10, 22, 3)
    joints[0, [0, 9]] = torch.from_numpy(poses)
    assert float(rows.of(joints).abs().max()) == 0.0


def test_solve_points_reaches_a_far_target_in_reach_limited_steps_and_never_gets_worse():
    w = torch.randn(5, 22 * 3, generator=torch.Generator().manual_seed(4)) * 0.3

    def joints_of(z):  # a smooth, bounded, nonlinear latent → joints map
        return torch.sin(z @ w).view(z.shape[0], 4, 22, 3)

    z = torch.zeros(1, 4, 5)
    rows = _res([1, 1, 1], [21, 21, 21], [0, 1, 2])
    rows = Residuals(rows.frames, rows.joints, rows.axes, np.array([0.3, -0.2, 0.25], np.float32))
    fit = solve_points(joints_of, z, rows, iterations=30, tol=1e-4, reach=0.1)
    assert fit.rms_before > 0.2 and fit.rms_after <= 1e-4
    assert fit.steps >= 3  # 0.45 m in steps of at most 0.1 m
    assert fit.jacobians < fit.steps  # Broyden-updated chord steps, not a fresh Jacobian per step
    unreachable = Residuals(rows.frames, rows.joints, rows.axes, np.array([5.0, 5.0, 5.0], np.float32))
    stuck = solve_points(joints_of, z, unreachable, iterations=10)
    assert stuck.rms_after <= stuck.rms_before  # sin() cannot reach 5: it stops without getting worse
