"""DNO: schedule, gradient normalisation, decorrelation (hand-computed), cancellation, the NaN guard,
trials, early stopping and a seeded regression on a tiny randomly initialised denoiser."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np
import pytest
import torch

from dno.optim.criteria import Criterion, JointTarget
from dno.optim.optimize import DNO, DNOConfig, decorrelation, lr_at, normalize_per_sample

F = 32


@pytest.fixture(scope="module")
def prior(tiny_prior):
    torch.set_num_threads(1)
    return tiny_prior


def _z(batch: int = 2, seed: int = 0) -> torch.Tensor:
    return torch.randn(batch, F, 263, generator=torch.Generator().manual_seed(seed))


def _target(prior, z: torch.Tensor, dx: float = 0.2) -> JointTarget:
    with torch.no_grad():
        j = prior.to_joints(prior.decode(z, 2)).numpy()
    return JointTarget.at(F, [(16, 21, tuple(j[0, 16, 21] + [dx, 0.0, 0.0])), (16, 0, tuple(j[0, 16, 0]))])


def test_lr_schedule_warmup_and_cosine():
    cfg = DNOConfig(steps=300, lr=0.05, warmup=50)
    assert lr_at(cfg, 0) == pytest.approx(0.05 / 50)
    assert lr_at(cfg, 49) == pytest.approx(0.05 * 0.5 * (1 + math.cos(math.pi * 49 / 300)))
    assert lr_at(cfg, 150) == pytest.approx(0.025)
    assert lr_at(cfg, 300) == pytest.approx(0.0, abs=1e-12)
    flat = DNOConfig(steps=10, lr=0.1, warmup=0, cosine=False)
    assert [lr_at(flat, i) for i in (0, 5, 9)] == [0.1, 0.1, 0.1]


def test_config_refuses_nonsense():
    with pytest.raises(ValueError, match="steps"):
        DNOConfig(steps=0)
    with pytest.raises(ValueError, match="lr"):
        DNOConfig(lr=-1.0)


def test_normalize_per_sample_unit_norm():
    g = torch.stack([torch.full((3, 4), 2.0), torch.zeros(3, 4), torch.arange(12.0).view(3, 4)])
    out, norm = normalize_per_sample(g)
    np.testing.assert_allclose(norm.numpy(), [math.sqrt(48), 0.0, math.sqrt(sum(i * i for i in range(12)))], rtol=1e-6)
    np.testing.assert_allclose(out.flatten(1).norm(dim=1).numpy(), [1.0, 0.0, 1.0], rtol=1e-6)


def test_decorrelation_hand_computed():
    # [1,2,3,4,5] → padded [1,2,3,4,5,0,0,0]: lag products mean 40/8 = 5 → 25;
    # pooled [1.5,3.5,2.5,0]: 14/4 = 3.5 → 12.25; pooled [2.5,1.25]: 3.125 → 9.765625.
    z = torch.tensor([1.0, 2, 3, 4, 5]).view(1, 5, 1)
    assert decorrelation(z).item() == pytest.approx(47.015625)
    alternating = torch.tensor([1.0, -1, 1, -1]).view(1, 4, 1)  # power of two: no padding; pooled to zeros
    assert decorrelation(alternating).item() == pytest.approx(1.0)
    both = torch.cat([z.expand(1, 5, 2), torch.zeros(1, 5, 2)])  # per sample; channels average
    np.testing.assert_allclose(decorrelation(both).numpy(), [47.015625, 0.0])


def test_gradient_normalisation_makes_steps_scale_free(prior):
    z = _z()
    crit = _target(prior, z)
    cfg = DNOConfig(steps=20, warmup=2, ddim_steps=2, lambda_decorr=0.0)
    a, b = DNO(prior, crit, z, cfg), DNO(prior, JointTarget(crit.target, crit.mask, weight=1e4), z, cfg)
    for _ in range(4):
        ia, ib = a.step(), b.step()
    np.testing.assert_allclose(ib.grad_norm / ia.grad_norm, 1e4, rtol=1e-3)
    torch.testing.assert_close(a.z, b.z, rtol=1e-4, atol=1e-5)


def test_dno_reduces_the_criterion(prior):
    z = _z()
    crit = _target(prior, z)
    d = DNO(prior, crit, z, DNOConfig(steps=60, lr=0.05, warmup=5, ddim_steps=2))
    first = d.step().terms["criterion"]
    res = d.run()
    assert res.reason == "steps" and res.steps == 60
    assert np.all(res.loss < 0.25 * first)
    assert res.joints.shape == (2, F, 22, 3) and res.z.shape == (2, F, 263)


def test_seeded_regression(prior):
    z = _z()
    d = DNO(prior, _target(prior, z), z, DNOConfig(steps=30, lr=0.05, warmup=5, ddim_steps=2, perturb=1e-3,
                                                   lambda_cont=1e-3, seed=7))
    infos = [d.step() for _ in range(30)]
    got = np.array([infos[0].terms["criterion"], infos[9].terms["criterion"], infos[-1].terms["criterion"]])
    expected = np.array([[0.0200000, 0.0405971], [0.0102361, 0.0195745], [0.0078091, 0.0113780]])
    np.testing.assert_allclose(got, expected, rtol=2e-3, atol=2e-6)
    assert infos[-1].terms["cont"][0] == pytest.approx(float((d.last_finite[0] - z[0]).norm()), rel=1e-5)


def test_cancel_between_steps(prior):
    z = _z(1)
    d = DNO(prior, _target(prior, z), z, DNOConfig(steps=100, warmup=0, ddim_steps=1))
    seen = []

    def callback(info):
        seen.append(info.step)
        if info.step == 2:
            d.cancel()

    res = d.run(callback)
    assert res.reason == "cancelled" and res.steps == 3 and seen == [0, 1, 2]


def test_cancel_from_another_thread(prior):
    z = _z(1)
    d = DNO(prior, _target(prior, z), z, DNOConfig(steps=100000, warmup=0, ddim_steps=1))
    started = threading.Event()
    out = {}
    worker = threading.Thread(target=lambda: out.setdefault("res", d.run(lambda info: started.set())))
    worker.start()
    assert started.wait(30)
    d.cancel()
    worker.join(30)
    assert out["res"].reason == "cancelled" and 0 < out["res"].steps < 100000


@dataclass(frozen=True, eq=False)
class _Poisoned(Criterion):
    """Test only: NaN for sample 0 on the given calls (counted in `calls`)."""

    inner: Criterion
    bad_calls: tuple[int, ...]
    calls: list = field(default_factory=list)

    def loss(self, joints, features):
        out = self.inner.loss(joints, features)
        self.calls.append(1)
        if len(self.calls) in self.bad_calls:
            out = out * torch.tensor([math.nan] + [1.0] * (len(out) - 1))
        return out


def test_nan_guard_reverts_to_last_finite_z(prior):
    z = _z()
    d = DNO(prior, _Poisoned(_target(prior, z), bad_calls=(4,)), z, DNOConfig(steps=20, warmup=0, ddim_steps=2))
    for _ in range(2):
        d.step()
    finite = d.z.clone()  # decoded at step 2 (finite)
    d.step()
    poisoned = d.z.clone()  # decoded at step 3, whose loss is NaN for sample 0
    info = d.step()
    assert info.reverted == (0,) and not np.isfinite(info.terms["total"][0])
    torch.testing.assert_close(d.z[0], finite[0], rtol=0, atol=0)  # back to the last z with a finite loss
    assert not torch.equal(poisoned[0], finite[0]) and not torch.equal(d.z[1], poisoned[1])
    assert d.lr_scale[0] == 0.5 and d.lr_scale[1] == 1.0
    later = d.step()
    assert later.reverted == () and np.all(np.isfinite(later.terms["total"]))
    res = d.run(max_steps=3)
    assert res.reverted == 1 and np.all(np.isfinite(res.loss))


def test_trials_keep_the_best(prior):
    z = _z()
    d = DNO(prior, _target(prior, z), z, DNOConfig(steps=10, warmup=0, ddim_steps=2, trials=3, trial_mix=0.5))
    totals = [d.step().terms["total"].reshape(3, 2) for _ in range(10)]
    res = d.result()
    np.testing.assert_allclose(res.loss, np.min(np.stack(totals), axis=(0, 1)), rtol=1e-6)
    assert res.z.shape == (2, F, 263) and d.z.shape == (6, F, 263)


def test_tolerance_and_plateau_stop(prior):
    z = _z(1)
    crit = _target(prior, z)
    loose = DNO(prior, crit, z, DNOConfig(steps=50, warmup=0, ddim_steps=1, tol=10.0))
    assert loose.run().reason == "tol" and loose.step_count == 1
    frozen = DNO(prior, crit, z, DNOConfig(steps=50, lr=1e-9, warmup=0, ddim_steps=1, patience=3))
    res = frozen.run()
    assert res.reason == "plateau" and res.steps == 4


def test_update_criterion_keeps_z_and_resets_best(prior):
    z = _z(1)
    d = DNO(prior, _target(prior, z, 0.2), z, DNOConfig(steps=40, warmup=10, ddim_steps=1))
    for _ in range(5):
        d.step()
    z_now = d.z.clone()
    d.update_criterion(_target(prior, z, -0.2), restart_schedule=True)
    assert torch.equal(d.z, z_now) and d.best_z is None and d.schedule_step == 0
    info = d.step()
    assert info.lr == pytest.approx(lr_at(d.cfg, 0)) and info.step == 5


def test_tolerance_stop_returns_the_motion_that_met_it(prior):
    z = _z(1)
    crit = _target(prior, z)
    d = DNO(prior, crit, z, DNOConfig(steps=200, warmup=5, ddim_steps=2, lambda_cont=1e-3, tol=0.01))
    res = d.run()
    assert res.reason == "tol"
    assert crit.loss(torch.as_tensor(res.joints), None).item() <= 0.01


def test_sgd_moves_z_by_lr_along_the_normalised_gradient(prior):
    z = _z(1)
    d = DNO(prior, _target(prior, z), z, DNOConfig(steps=10, lr=0.3, warmup=0, cosine=False, ddim_steps=1,
                                                   lambda_decorr=0.0, optimizer="sgd", momentum=0.0))
    d.step()
    assert float((d.z - z).norm()) == pytest.approx(0.3, rel=1e-4)
    with pytest.raises(ValueError, match="optimizer"):
        DNOConfig(optimizer="lbfgs")


def test_a_grad_mask_freezes_the_masked_latent_frames_and_keeps_the_step_unit_norm(prior):
    z = _z(1)
    mask = np.zeros(F, np.float32)
    mask[10:20] = 1.0
    cfg = DNOConfig(steps=10, lr=0.3, warmup=0, cosine=False, ddim_steps=1, lambda_decorr=0.0, optimizer="sgd",
                    momentum=0.0)
    d = DNO(prior, _target(prior, z), z, cfg, grad_mask=mask)
    d.step()
    moved = (d.z - z)[0].norm(dim=-1)  # (F,)
    assert float(moved[:10].abs().max()) == 0.0 and float(moved[20:].abs().max()) == 0.0
    assert float((d.z - z).norm()) == pytest.approx(0.3, rel=1e-4)  # the whole step goes to the free frames
    d.set_grad_mask(None)
    d.step()
    assert float((d.z - z)[0, :10].abs().max()) > 0.0
    with pytest.raises(ValueError, match="broadcast"):
        d.set_grad_mask(np.ones(F + 1, np.float32))
