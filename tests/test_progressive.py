"""Progressive distillation on the tiny prior: each stage's chain is an even pick of the stage before's, a
step's target lands exactly where the teacher's steps land, a stage brings its short chain nearer the
teacher's, a stopped run resumes to the same weights, and the last stage is a Prior's student chain."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from dno.motion.representation import joints_to_features
from dno.prior.data import Takes
from dno.prior.diffusion import ALPHA_BAR, ddim_sample, ddim_step, q_sample
from dno.prior.distill import attach_student, latents
from dno.prior.prior import load_prior
from dno.prior.progressive import (
    VAL_SEED,
    ProgressiveConfig,
    distill,
    stage_path,
    stage_timesteps,
    step_target,
    validation,
)
from tests import synth

CFG = ProgressiveConfig(teacher_steps=8, chains=(4, 2), steps=6, batch=4, lengths=(24, 32), lr=2e-3, warmup=1,
                        save_every=3, val=4, val_frames=32)


@pytest.fixture(scope="module")
def takes() -> Takes:
    feats = [joints_to_features(synth.motion(48, s), synth.offsets()).astype(np.float32) for s in range(4)]
    return Takes(feats, synth.offsets(), np.ones(4, int), np.ones(4, int), [f"t{s}" for s in range(4)], ["a"], ["b"])


@pytest.fixture(scope="module")
def run(tiny_prior, takes, tmp_path_factory):
    torch.set_num_threads(1)
    path = tmp_path_factory.mktemp("pd")
    distill(path, tiny_prior, CFG, takes, log=lambda line: None)
    return path


def test_each_stage_picks_the_stage_befores_steps():
    cfg = ProgressiveConfig()
    chains = [stage_timesteps(cfg, k) for k in range(4)]
    assert [len(c) for c in chains] == [20, 10, 5, 2]
    assert chains[0][0] == 999 and chains[0][-1] == 0
    for fine, coarse in zip(chains, chains[1:], strict=False):
        assert coarse[0] == 999 and set(coarse) <= set(fine)
    assert chains[3] == [999, 763]
    with pytest.raises(ValueError, match="shorten"):
        ProgressiveConfig(chains=(10, 10))


def test_a_steps_target_lands_where_the_teachers_steps_land(tiny_prior):
    fine, coarse = [999, 700, 400, 100], [999, 400]
    x0 = torch.randn(3, 16, 263)
    step = lambda x, t, t_next, x0: ddim_step(x, x0, ALPHA_BAR[t], ALPHA_BAR[t_next])  # noqa: E731
    with torch.no_grad():
        x_a = q_sample(x0, torch.full((3,), 999), torch.randn_like(x0))
        x = x_a
        for t, t_next in ((999, 700), (700, 400)):  # two steps of the teacher's chain
            x = step(x, t, t_next, tiny_prior.model(x, torch.full((3,), t)))
        target = step_target(tiny_prior.model, x_a, 0, coarse, fine)
        torch.testing.assert_close(step(x_a, 999, 400, target), x, atol=1e-4, rtol=1e-4)
        x_b = q_sample(x0, torch.full((3,), 400), torch.randn_like(x0))  # the last step: the teacher's own output
        torch.testing.assert_close(step_target(tiny_prior.model, x_b, 1, coarse, fine),
                                   ddim_sample(tiny_prior.model, x_b, [400, 100]))


def test_a_stage_brings_its_chain_nearer_the_teachers(run, tiny_prior):
    with torch.no_grad():
        reference = ddim_sample(tiny_prior.model, latents(VAL_SEED, CFG.val, CFG.val_frames), stage_timesteps(CFG, 0))
    student = attach_student(replace(tiny_prior), stage_path(run, 1)).student
    before = validation(tiny_prior, tiny_prior.model, CFG, 1, reference)  # the teacher's own 4-step chain
    after = validation(tiny_prior, student, CFG, 1, reference)
    assert after["val_feat"] < before["val_feat"]


def test_a_stopped_run_resumes_to_the_same_weights(run, tiny_prior, takes, tmp_path):
    distill(tmp_path, tiny_prior, replace(CFG, stop_at=3), takes, log=lambda line: None)
    assert (tmp_path / "last.pt").exists() and not stage_path(tmp_path, 1).exists()
    distill(tmp_path, tiny_prior, CFG, takes, log=lambda line: None)
    for stage in (1, 2):
        a = torch.load(stage_path(run, stage), weights_only=False)["student"]
        b = torch.load(stage_path(tmp_path, stage), weights_only=False)["student"]
        assert all(torch.equal(a[k], b[k]) for k in a)


def test_the_last_stage_is_the_priors_student_chain(run, tiny_prior, tmp_path):
    prior = attach_student(replace(tiny_prior), stage_path(run, 2))
    assert prior.student_timesteps() == stage_timesteps(CFG, 2) and len(prior.student_timesteps()) == 2
    assert prior.info["student"]["stage"] == 2
    z = torch.randn(2, 24, 263)
    with torch.no_grad():
        by_hand = ddim_sample(prior.student, z, prior.student_timesteps())
        torch.testing.assert_close(prior.decode(z, student=True), by_hand)
    prior.save(tmp_path / "with_student.pt", half=False)  # a prior file carries the student's own chain
    again = load_prior(tmp_path / "with_student.pt")
    assert again.student_timesteps() == prior.student_timesteps()
    with torch.no_grad():
        torch.testing.assert_close(again.decode(z, student=True), by_hand)
