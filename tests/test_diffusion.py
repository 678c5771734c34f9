import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from dno.prior.diffusion import ALPHA_BAR, ddim_invert, ddim_sample, ddim_timesteps, q_sample
from dno.prior.model import Denoiser, ModelConfig
from dno.prior.train import TINY


def test_schedule_shape_and_monotone():
    assert ALPHA_BAR.shape == (1000,)
    assert (ALPHA_BAR[1:] < ALPHA_BAR[:-1]).all()
    assert 0.999 < ALPHA_BAR[0] < 1.0 and ALPHA_BAR[-1] < 1e-4


def test_ddim_timesteps_exact():
    assert ddim_timesteps(1) == [999]
    assert ddim_timesteps(2) == [999, 0]
    assert ddim_timesteps(4) == [999, 666, 333, 0]
    assert ddim_timesteps(10)[:3] == [999, 888, 777]
    assert len(ddim_timesteps(50)) == 50 and ddim_timesteps(50)[-1] == 0


def test_shifted_timesteps_exact_and_divide_the_snr_by_shift_squared():
    assert ddim_timesteps(10, shift=1.0) == ddim_timesteps(10)
    assert ddim_timesteps(10, shift=8) == [999, 985, 970, 953, 933, 905, 865, 792, 621, 0]
    assert ddim_timesteps(4, shift=8) == [999, 953, 865, 0]
    snr = ALPHA_BAR / (1 - ALPHA_BAR)
    for even, shifted in zip(ddim_timesteps(10)[2:-2], ddim_timesteps(10, shift=4)[2:-2], strict=True):
        assert math.log(snr[even] / snr[shifted]) == pytest.approx(2 * math.log(4), abs=0.05)
    with pytest.raises(ValueError, match="shift"):
        ddim_timesteps(10, shift=0.5)


@given(st.integers(2, 200), st.floats(1.0, 1000.0))
def test_shifted_timesteps_descend_strictly_from_the_noisiest_step_to_zero(n, shift):
    steps = ddim_timesteps(n, shift=shift)
    assert len(steps) == n and steps[0] == 999 and steps[-1] == 0
    assert all(a > b for a, b in zip(steps, steps[1:], strict=False))


def test_ddim_with_an_oracle_denoiser_returns_its_x0():
    x0 = torch.randn(2, 16, 263, dtype=torch.float64)
    z = torch.randn_like(x0)
    out = ddim_sample(lambda x, t: x0, z, ddim_timesteps(8))
    assert torch.equal(out, x0)


def test_ddim_is_deterministic_and_differentiable():
    torch.manual_seed(0)
    model = Denoiser(TINY).eval()
    z = torch.randn(2, 24, 263, requires_grad=True)
    a = ddim_sample(model, z, ddim_timesteps(5))
    b = ddim_sample(model, z, ddim_timesteps(5))
    assert torch.equal(a, b)
    a.square().mean().backward()
    assert torch.isfinite(z.grad).all() and z.grad.abs().sum() > 0


def test_inversion_of_an_oracle_is_exact():
    # With a perfect x0 oracle, inversion finds a latent that DDIM maps back to x0 exactly.
    x0 = torch.randn(1, 12, 263, dtype=torch.float64)
    steps = ddim_timesteps(6)
    z = ddim_invert(lambda x, t: x0, x0, steps)
    assert torch.allclose(ddim_sample(lambda x, t: x0, z, steps), x0)
    assert torch.isfinite(z).all()


def test_inversion_round_trip_with_a_model(one_torch_thread):
    # A v-output tiny model passes its input through at low noise, so its chain keeps what the latent
    # says (two random latents give motions 6 apart) and the round trip means something. Measured on
    # seed 1 (|x0| up to 4.7): 50 steps bring the motion back within 0.19 and the latent within 0.20 (100
    # steps: 0.097); the error is first order in the step size (0.73 with 12 steps); another model's chain
    # on the latent gives another motion (4.6 away).
    torch.manual_seed(1)
    cfg = ModelConfig(**{**TINY.to_dict(), "output": "v"})
    model, other = Denoiser(cfg).eval(), Denoiser(cfg).eval()
    z0 = torch.randn(1, 20, 263)
    x0, z, error = {}, {}, {}
    with torch.no_grad():
        for n in (12, 50):
            steps = ddim_timesteps(n)
            x0[n] = ddim_sample(model, z0, steps)
            z[n] = ddim_invert(model, x0[n], steps)
            error[n] = float((ddim_sample(model, z[n], steps) - x0[n]).abs().max())
        other_model = float((ddim_sample(other, z[50], ddim_timesteps(50)) - x0[50]).abs().max())
    assert float(x0[50].abs().max()) > 3.0
    assert error[50] < 0.3 and float((z[50] - z0).abs().max()) < 0.3, error
    assert error[12] > 3 * error[50], error
    assert other_model > 2.0, other_model


def test_q_sample_statistics():
    g = torch.Generator().manual_seed(0)
    x0 = torch.ones(4000, 1, 1, dtype=torch.float64)
    t = torch.full((4000,), 500)
    xt = q_sample(x0, t, torch.randn(x0.shape, generator=g, dtype=torch.float64))
    ab = ALPHA_BAR[500]
    assert abs(xt.mean() - ab.sqrt()) < 0.05 and abs(xt.var() - (1 - ab)) < 0.05


def test_v_output_passes_the_input_through_scaled_by_the_signal_level():
    torch.manual_seed(0)
    x0_model = Denoiser(TINY).eval()
    v_model = Denoiser(ModelConfig(**{**TINY.to_dict(), "output": "v"})).eval()
    v_model.load_state_dict(x0_model.state_dict())
    x, t = torch.randn(2, 16, 263), torch.tensor([10, 700])
    ab = ALPHA_BAR[t].float()[:, None, None]
    with torch.no_grad():
        expected = ab.sqrt() * x - (1 - ab).sqrt() * x0_model(x, t)
        torch.testing.assert_close(v_model(x, t), expected)
    with torch.no_grad():
        v_model.out_conv.weight.zero_()
        v_model.out_conv.bias.zero_()
        torch.testing.assert_close(v_model(x, t), ab.sqrt() * x)
    with pytest.raises(ValueError, match="unknown output 'eps'"):
        Denoiser(ModelConfig(**{**TINY.to_dict(), "output": "eps"}))


def test_shifted_steps_move_training_toward_low_snr():
    from dno.prior.diffusion import shifted_steps

    u = torch.rand(200_000, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    even, shifted = shifted_steps(u, 1.0), shifted_steps(u, 8.0)
    assert (even >= 990).double().mean() == pytest.approx(0.01, abs=0.002)  # shift 1: uniform steps
    assert (shifted >= 990).double().mean() == pytest.approx(0.0735, abs=0.005)
    assert (shifted < 100).double().mean() == pytest.approx(0.0082, abs=0.002)


def test_adaln_blocks_start_as_the_identity_and_then_carry_the_step_and_labels():
    torch.manual_seed(0)
    cfg = ModelConfig(**{**TINY.to_dict(), "layers": 2, "num_content": 3, "num_style": 2, "conditioning": "adaln"})
    model = Denoiser(cfg).eval()
    x = torch.randn(1, 16, 263)
    with torch.no_grad():
        at = [model(x, torch.tensor([t]), torch.tensor([c]), torch.tensor([c % 2])) for t, c in ((5, 0), (900, 2))]
        torch.testing.assert_close(at[0], at[1])  # zero modulations: the condition is not yet used
        h = model.in_conv(x.transpose(1, 2)).transpose(1, 2) + model.pos[1:17]
        plain = model.out_conv(model.norm(h).transpose(1, 2)).transpose(1, 2)
        torch.testing.assert_close(at[0], plain)  # and every block is the identity
        for block in model.blocks:
            torch.nn.init.normal_(block.modulation.weight, std=0.1)
        steps = [model(x, torch.tensor([t])) for t in (5, 900)]
        labels = [model(x, torch.tensor([5]), torch.tensor([c]), torch.tensor([0])) for c in (1, 2)]
    assert (steps[0] - steps[1]).abs().max() > 1e-3 and (labels[0] - labels[1]).abs().max() > 1e-3
    with pytest.raises(ValueError, match="unknown conditioning 'film'"):
        Denoiser(ModelConfig(**{**TINY.to_dict(), "conditioning": "film"}))


def test_token_conditioning_still_loads_files_that_predate_the_field(tmp_path):
    token = Denoiser(ModelConfig(**{**TINY.to_dict(), "conditioning": "token"})).eval()
    cfg = token.cfg.to_dict()
    del cfg["conditioning"]
    from dno.prior.prior import Prior, load_prior

    prior = Prior(token, torch.zeros(263), torch.ones(263), torch.zeros(22, 3).numpy(), [], [])
    prior.save(tmp_path / "p.pt", half=False)
    ck = torch.load(tmp_path / "p.pt", weights_only=False)
    ck["model_config"] = cfg
    torch.save(ck, tmp_path / "p.pt")
    loaded = load_prior(tmp_path / "p.pt")
    assert loaded.model.cfg.conditioning == "token"
    x, t = torch.randn(1, 8, 263), torch.tensor([300])
    torch.testing.assert_close(loaded.model(x, t), token(x, t))
