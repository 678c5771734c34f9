"""Distribution matching for the student (`dno.prior.dmd`), on the tiny prior: its gradient points from
the fake score's x0 to the teacher's, a run trains the fake score on the student's motions, resumes to
the same weights, and its snapshots are students a prior can carry."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from dno.prior.distill import DistillConfig, attach_student, latents, make_pairs, train_student
from dno.prior.dmd import DMDConfig, dm_loss, train_dmd

PAIRS = DistillConfig(pairs=12, pair_batch=4, lengths=(24, 32), val_chunks=1, teacher_steps=4, steps=4, batch=4,
                      lr=2e-3, warmup=1, save_every=4, snapshot_every=4)
CFG = DMDConfig(pairs=12, pair_batch=4, val_chunks=1, steps=6, batch=2, lr=1e-3, lr_fake=1e-3, warmup=1, save_every=3,
                snapshot_every=3)


@pytest.fixture(scope="module")
def teacher(tmp_path_factory, tiny_prior):
    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("pairs")
    make_pairs(run, tiny_prior, PAIRS, log=lambda line: None)
    train_student(run, tiny_prior, PAIRS, log=lambda line: None)
    return run, attach_student(replace(tiny_prior), run / "student_00004.pt")


def test_the_matching_gradient_is_the_fake_x0_minus_the_teachers(teacher):
    _, prior = teacher
    x = prior.decode(latents(3, 2, 24), student=True).detach().requires_grad_(True)
    t, noise = torch.tensor([300, 700]), torch.randn(2, 24, 263, generator=torch.Generator().manual_seed(0))
    dm_loss(prior, prior.model, x, t, noise).backward()  # fake = teacher: nothing to match
    assert float(x.grad.abs().max()) == 0.0
    shifted = torch.nn.Sequential()  # a fake score whose x0 is the input itself: a different distribution
    shifted.forward = lambda xt, tt: xt
    x.grad = None
    dm_loss(prior, shifted, x, t, noise).backward()
    with torch.no_grad():
        from dno.prior.diffusion import q_sample

        xt = q_sample(x, t, noise)
        real = prior.model(xt, t)
        norm = (x - real).abs().mean(dim=(1, 2), keepdim=True)
        want = (xt - real) / norm / x.numel()
    torch.testing.assert_close(x.grad, want)


def test_a_run_trains_the_fake_and_resumes_to_the_same_weights(teacher, tmp_path):
    pairs_dir, prior = teacher
    whole = train_dmd(tmp_path / "whole", prior, pairs_dir, CFG, log=lambda line: None)
    fake_losses = [row["fake"] for row in whole.log]
    assert len(fake_losses) == 6 and all(v > 0 for v in fake_losses)
    moved = [not torch.equal(a, b) for a, b in zip(whole.other.state_dict().values(),
                                                     prior.model.state_dict().values(), strict=True)]
    assert any(moved)
    first = train_dmd(tmp_path / "split", prior, pairs_dir, replace(CFG, stop_at=3), log=lambda line: None)
    assert first.step == 3
    resumed = train_dmd(tmp_path / "split", prior, pairs_dir, CFG, log=lambda line: None)
    assert resumed.step == 6
    for a, b in zip(whole.ema.state_dict().values(), resumed.ema.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    carried = attach_student(replace(prior), tmp_path / "whole" / "student_00006.pt")
    assert carried.info["student"]["dmd_config"]["steps"] == 6
    with torch.no_grad():
        torch.testing.assert_close(carried.decode(latents(0, 1, 24), student=True),
                                   whole.ema(latents(0, 1, 24), torch.full((1,), 999)), atol=2e-3, rtol=1e-2)


def test_the_adversarial_run_trains_its_critic_and_resumes_to_the_same_weights(teacher, tmp_path):
    from dno.prior.adversarial import AdversarialConfig, Critic, train_adversarial

    assert Critic(16)(torch.zeros(3, 30, 263)).shape == (3, 8)
    pairs_dir, prior = teacher
    cfg = AdversarialConfig(pairs=12, pair_batch=4, val_chunks=1, real="teacher", steps=4, batch=2, lr=1e-3,
                            warmup=1, width=16, save_every=2, snapshot_every=2)
    whole = train_adversarial(tmp_path / "whole", prior, pairs_dir, cfg, log=lambda line: None)
    assert [row["step"] for row in whole.log] == [1, 2, 3, 4] and all(row["critic"] > 0 for row in whole.log)
    train_adversarial(tmp_path / "split", prior, pairs_dir, replace(cfg, stop_at=2), log=lambda line: None)
    resumed = train_adversarial(tmp_path / "split", prior, pairs_dir, cfg, log=lambda line: None)
    for a, b in zip(whole.ema.state_dict().values(), resumed.ema.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    for a, b in zip(whole.other.state_dict().values(), resumed.other.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    assert not torch.equal(whole.ema.state_dict()["out_conv.weight"], prior.student.state_dict()["out_conv.weight"])
