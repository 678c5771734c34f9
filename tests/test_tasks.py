"""Task builders and baselines on a tiny random prior and synthetic motions (shapes, masks, defaults)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dno.motion.placement import HEADING_SIGMA, canonicalize
from dno.optim import baselines, tasks
from dno.optim.criteria import FootSkating, Grounded, Jerk, JointTarget
from dno.optim.offsets import OffsetFit
from dno.optim.optimize import DNOConfig
from tests import synth

F = 32


@pytest.fixture(scope="module")
def prior(tiny_prior_of):
    torch.set_num_threads(1)
    return tiny_prior_of(1)


@pytest.fixture(scope="module")
def clips() -> np.ndarray:
    placed = [canonicalize(synth.motion(F, s), floor=False, sigma=HEADING_SIGMA) for s in (0, 1)]
    return np.stack(placed).astype(np.float32)


def test_refinement_and_completion_masks(clips):
    ref = tasks.paper_refinement(clips, steps=5, ddim_steps=2)
    assert ref.observed.all() and ref.z_init.shape == (2, F, 263) and ref.cfg.steps == 5
    assert ref.cfg.lr == 0.05 and ref.cfg.warmup == 50 and ref.cfg.lambda_decorr == 1e3
    assert isinstance(ref.criterion, JointTarget)  # the paper's criterion unless a Jerk weight is asked for
    assert ref.offsets is None and tasks.paper_refinement(clips).cfg.steps == 500
    smooth = tasks.paper_refinement(clips, steps=5, ddim_steps=2, jerk=1e-7)
    target, jerk = smooth.criterion.terms
    assert isinstance(target, JointTarget) and isinstance(jerk, Jerk) and jerk.weight == 1e-7
    comp = tasks.completion(clips, joint_set=8, steps=5)
    assert comp.observed.sum(-1).max() == 8 and set(np.flatnonzero(comp.observed[0, 0])) == set(tasks.JOINT_SETS[8])
    assert comp.criterion.mask[:, :, 1].sum() == 0  # the left hip is not observed
    with pytest.raises(ValueError, match="joint set"):
        tasks.completion(clips, joint_set=7)


def test_inbetween_constrains_first_and_last_frames(clips):
    task = tasks.inbetween(clips[:, 0], clips[:, -1], F, steps=5)
    assert task.observed[:, [0, -1]].all() and not task.observed[:, 1:-1].any()
    assert tasks.inbetween(clips[:, 0], clips[:, -1], F).cfg.steps == tasks.INBETWEEN_STEPS == 1000
    j = torch.as_tensor(clips)
    assert task.stop.loss(j, torch.zeros(2, F, 263)).max() < 1e-10  # the key poses are the clips'
    assert task.criterion.loss(j, None).min() > 0  # ... and the criterion adds the Jerk term
    assert task.cfg.lambda_decorr == tasks.SPARSE_DECORR


def test_inbetween_through_the_student_takes_its_own_settings_unless_given(clips):
    chain = tasks.inbetween(clips[:, 0], clips[:, -1], F).cfg
    student = tasks.inbetween(clips[:, 0], clips[:, -1], F, student=True).cfg
    assert (chain.lr, chain.lambda_decorr) == (0.05, tasks.SPARSE_DECORR)
    assert (student.lr, student.lambda_decorr, student.steps) == (0.4, 0.0, 2000) and student.student
    assert chain.steps == tasks.INBETWEEN_STEPS == 1000
    given = tasks.inbetween(clips[:, 0], clips[:, -1], F, student=True, lr=0.05, lambda_decorr=100.0, steps=7).cfg
    assert (given.lr, given.lambda_decorr, given.steps) == (0.05, 100.0, 7)


def test_blend_aligns_the_second_motion_and_leaves_a_window(clips):
    task, target = tasks.blend(clips[:, :20], clips[::-1, :20], window=10, steps=5)
    assert target.shape == (2, 40, 22, 3) and task.cfg.lambda_cont == 0.0 and task.cfg.perturb == 0.0
    assert not task.observed[:, 15:25].any() and task.observed[:, :15].all() and task.observed[:, 25:].all()
    np.testing.assert_allclose(target[:, 20, 0, [0, 2]], clips[:, 19, 0, [0, 2]], atol=1e-5)  # b starts where a ends
    assert tasks.blend(clips[:, :20], clips[:, :20], steps=5)[0].cfg.steps == 5
    assert task.cfg.lambda_decorr == tasks.BLEND_DECORR
    plain, target = tasks.blend(clips[:, :20], clips[::-1, :20], steps=5, jerk=0.0)
    j = torch.as_tensor(target)
    assert plain.stop is None and torch.equal(task.stop.loss(j, None), plain.criterion.loss(j, None))
    assert (task.criterion.loss(j, None) > task.stop.loss(j, None)).all()  # the default adds the Jerk term


def test_edit_preserves_content_and_stops_on_the_target(prior):
    z = tasks.random_latent(1, F, 3)
    with torch.no_grad():
        j = prior.to_joints(prior.decode(z, 2)).numpy()
    target = JointTarget.at(F, [(16, 21, tuple(j[0, 16, 21] + [0.1, 0.0, 0.0]))])
    task = tasks.edit(prior, z, target, [16], steps=20, ddim_steps=2, warmup=0)
    assert task.stop is target and task.cfg.lambda_cont > 0 and torch.equal(task.z_start, z)
    first = target.loss(torch.as_tensor(j), None).item()
    res = tasks.solve(prior, task)
    assert res.steps == 20
    with torch.no_grad():
        final = target.loss(torch.as_tensor(res.joints), None).item()
    assert final < first


def test_obstacle_task(prior):
    task = tasks.obstacle(np.array([0.0, 3.0]), np.array([[0.0, 1.5]]), np.array([0.5]), frames=F, batch=2, steps=3,
                          ddim_steps=1)
    assert task.z_init.shape == (2, F, 263)
    assert tasks.solve(prior, task).steps == 3


def test_fit_latent_reports_errors(prior, clips):
    fit = tasks.fit_latent(prior, clips, ddim_steps=2, steps=15, warmup=0)
    assert fit.z.shape == (2, F, 263) and fit.joints.shape == clips.shape and fit.steps == 15
    assert np.all(np.isfinite(fit.inversion_cm)) and np.all(fit.fit_cm <= fit.inversion_cm + 1e-3)


def test_loss_guided_moves_toward_the_target(prior, clips):
    crit = tasks.dense_target(clips, np.ones(clips.shape[:3], bool))
    z = tasks.random_latent(2, F, 0)
    plain = prior.to_joints(baselines.loss_guided(prior, crit, z, ddim_steps=2, scale=0.0))
    guided = prior.to_joints(baselines.loss_guided(prior, crit, z, ddim_steps=2, scale=2.0, iters=3))
    assert (crit.loss(guided, None) < crit.loss(plain, None)).all()


def test_sdedit_timesteps_and_output(prior, clips):
    assert baselines.sdedit_timesteps(300, 4) == [300, 200, 100, 0]
    with pytest.raises(ValueError, match="start step"):
        baselines.sdedit_timesteps(1000, 4)
    out = baselines.sdedit(prior, clips, 200, ddim_steps=2)
    assert out.shape == (2, F, 263) and torch.isfinite(out).all()


def test_no_prior_and_smoothing(clips):
    rng = np.random.default_rng(0)
    noisy = clips + rng.normal(0, 0.05, clips.shape).astype(np.float32)
    crit = tasks.dense_target(noisy, np.ones(clips.shape[:3], bool))
    lengths = np.linalg.norm(synth.offsets(), axis=-1)
    fit = baselines.no_prior(crit, noisy, lengths, steps=50)
    err = lambda a: np.linalg.norm(a - clips, axis=-1).mean()  # noqa: E731
    assert err(fit) < err(noisy) and err(baselines.smooth(noisy, 2.0)) < err(noisy)


def test_task_settings_are_overridable(clips):
    task = tasks.paper_refinement(clips, steps=7, ddim_steps=3, lr=0.2, warmup=0)
    assert task.cfg == DNOConfig(steps=7, ddim_steps=3, lr=0.2, warmup=0)


def test_refinements_default_adds_foot_terms_jerk_and_offsets_and_takes_the_student_if_there_is_one(clips):
    task = tasks.refinement(clips)
    target, jerk, skating, grounded = task.criterion.terms
    assert isinstance(target, JointTarget) and isinstance(jerk, Jerk) and jerk.weight == tasks.REFINE_JERK
    assert isinstance(skating, FootSkating) and isinstance(grounded, Grounded)
    assert skating.weight == grounded.weight == tasks.REFINE_FEET
    assert task.cfg.steps == tasks.REFINE_STEPS and task.cfg.student is None
    assert task.offsets == OffsetFit() and np.array_equal(task.goal, clips)
    assert task.stop is target  # the dense targets: what the editor's lead and its objective measure
    bare = tasks.refinement(clips, feet=0.0, jerk=0.0, offsets=None, student=False)
    assert isinstance(bare.criterion, JointTarget) and bare.goal is None and bare.cfg.student is False


def test_refinements_lead_fits_the_smoothed_inputs_features_first_then_the_joints(prior, clips):
    task = tasks.refinement(clips, steps=6, ddim_steps=2, lead_steps=2, offsets=None)
    assert task.lead.shape == clips.shape and task.lead_steps == 2
    assert np.abs(task.lead - clips).max() > 0  # smoothed, not the input itself
    calls = []
    res = tasks.solve(prior, task, lambda info: calls.append(info.step))
    assert len(calls) == 6 and res.steps == 4  # the lead's 2 steps, then the rest of the schedule
    assert tasks.refinement(clips, lead_steps=0).lead is None


def test_refinement_through_a_prior_without_a_student_decodes_by_its_chain_and_adds_the_offsets(prior, clips):
    rng = np.random.default_rng(1)
    noisy = clips + rng.normal(0, 0.05, clips.shape).astype(np.float32)
    task = tasks.refinement(noisy, steps=4, ddim_steps=2, warmup=0)
    res = tasks.solve(prior, task)
    with torch.no_grad():
        plain = prior.to_joints(prior.decode(res.z, 2)).numpy()
    np.testing.assert_allclose(res.joints, plain + res.offsets, atol=1e-5)
    err = lambda a: np.linalg.norm(a - clips, axis=-1).mean()  # noqa: E731
    assert err(res.joints) < err(plain)  # the tiny prior's motion is far off; the offsets bring the input back


def test_polish_pins_the_key_poses_down_after_dno_and_never_makes_them_worse(prior, clips):
    task = tasks.inbetween(clips[:, 0], clips[:, -1], F, steps=10, ddim_steps=2, warmup=2)
    res = tasks.solve(prior, task)
    rows = tasks.point_rows(task.stop, 1)
    assert rows is not None and len(rows) == 2 * 22 * 3
    polished = tasks.polish(prior, task, res, iterations=4)
    before, after = task.stop.loss(torch.as_tensor(res.joints), None), polished.loss
    assert np.all(after <= before.numpy() + 1e-9) and float(after.sum()) < float(before.sum())
    assert polished.joints.shape == res.joints.shape and polished.z.shape == res.z.shape
    dense = tasks.dense_target(clips, np.ones(clips.shape[:3], bool))
    assert tasks.point_rows(dense) is None  # thousands of rows: DNO's job, not Gauss-Newton's


def test_a_warm_latent_keeps_its_end_frames_and_varies_by_seed_in_between():
    z = tasks.random_latent(1, 80, seed=0)
    a, b = tasks.warm_latent(z, seed=1), tasks.warm_latent(z.numpy(), seed=2)
    assert torch.equal(a[:, [0, -1]], z[:, [0, -1]]) and torch.equal(b[:, [0, -1]], z[:, [0, -1]])
    assert not torch.allclose(a[:, 40], b[:, 40])
    m = tasks.WARM_MIX  # frames WARM_RAMP or more from the ends: sqrt(1 - m²) z + m ε exactly
    eps = tasks.random_latent(1, 80, seed=1)
    assert torch.allclose(a[:, 40], np.sqrt(1 - m * m) * z[:, 40] + m * eps[:, 40], atol=1e-6)
    assert torch.equal(tasks.warm_latent(z, seed=1, mix=0.0), z)
