import copy
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from dno.motion.representation import joints_to_features
from dno.prior.data import WindowSampler, draw_windows, load_takes, pad_short, write_cache
from dno.prior.model import Denoiser, ModelConfig
from dno.prior.prior import load_prior
from dno.prior.train import TINY, TrainConfig, train
from tests import synth

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    """A cache of synthetic takes (no mocap needed): 8 train, 2 val, one shorter than 40 frames."""
    path = tmp_path_factory.mktemp("cache") / "synth.npz"
    lengths = [90, 120, 70, 30, 100, 85, 95, 110, 80, 60]
    feats = [joints_to_features(synth.motion(n, seed=i), synth.offsets()) for i, n in enumerate(lengths)]
    meta = [(i < 8, 1 + i % 2, 1, f"take{i}") for i in range(len(lengths))]
    write_cache(path, feats, meta, ["walk", "wave"], ["normal"], synth.offsets())
    return path


def test_takes_split_and_padding(cache):
    train_takes, val_takes = load_takes("train", cache), load_takes("val", cache)
    assert len(train_takes.features) == 8 and len(val_takes.features) == 2
    assert train_takes.lengths().min() == 40  # the 30-frame take is padded, not dropped
    padded = pad_short(np.ones((30, 263), np.float32))
    assert padded.shape == (40, 263) and padded[0, 0] == 0.0 and padded[5:35].min() == 1.0


def test_takes_of_some_contents_only(cache):
    takes = load_takes("train", cache)
    walks = takes.only(["walk"])
    assert len(walks.features) == 4 and set(walks.content) == {1}
    assert walks.names == [n for n, c in zip(takes.names, takes.content, strict=True) if c == 1]
    assert len(takes.only(["walk", "wave"]).features) == 8
    with pytest.raises(ValueError, match="choose from: walk, wave"):
        takes.only(["moonwalk"])


def test_sampler_batches_have_one_length_within_bounds(cache):
    sampler = WindowSampler(load_takes("train", cache), seed=0)
    for _ in range(20):
        feats, content, style = sampler.batch(4)
        assert feats.shape[0] == 4 and 40 <= feats.shape[1] <= 120 and feats.shape[2] == 263
        assert set(content) <= {1, 2} and set(style) == {1}


def test_short_training_run_loss_falls_and_resumes(cache, tmp_path):
    torch.manual_seed(0)
    takes = load_takes("train", cache)
    mcfg = ModelConfig(**{**TINY.to_dict(), "num_content": 2, "num_style": 1})
    cfg = TrainConfig(steps=150, batch=8, lr=2e-3, warmup=10, save_every=50)
    train(tmp_path / "run", cfg, mcfg, takes, progress=False)
    log = torch.load(tmp_path / "run" / "last.pt", weights_only=False)["log"]
    first = np.mean([r["total"] for r in log[:20]])
    last = np.mean([r["total"] for r in log[-20:]])
    assert last < 0.5 * first
    # Resume: asking for more steps continues from the checkpoint's step, not from zero.
    prior = train(tmp_path / "run", TrainConfig(**{**cfg.__dict__, "steps": 160}), mcfg, takes, progress=False)
    assert len(torch.load(tmp_path / "run" / "last.pt", weights_only=False)["log"]) == 160
    prior.save(tmp_path / "p.pt")
    loaded = load_prior(tmp_path / "p.pt")
    a = loaded.sample(2, 40, seed=3, ddim_steps=4, content="walk")
    b = loaded.sample(2, 40, seed=3, ddim_steps=4, content="walk")
    assert a.shape == (2, 40, 22, 3) and np.array_equal(a, b)


def test_stop_at_ends_the_run_early_on_the_schedule_of_steps_and_resumes_from_there(cache, tmp_path):
    from dno.prior.train import _lr

    takes = load_takes("train", cache)
    mcfg = ModelConfig(**{**TINY.to_dict(), "num_content": 2, "num_style": 1})
    cfg = TrainConfig(steps=40, batch=4, warmup=2, save_every=100, stop_at=12)
    prior = train(tmp_path / "run", cfg, mcfg, takes, progress=False)
    state = torch.load(tmp_path / "run" / "last.pt", weights_only=False)
    assert state["step"] == 12 and len(state["log"]) == 12 and prior.info["train_steps"] == 12
    assert state["opt"]["param_groups"][0]["lr"] == pytest.approx(_lr(11, cfg))  # the 40-step cosine, not 12
    train(tmp_path / "run", TrainConfig(**{**cfg.__dict__, "stop_at": 15}), mcfg, takes, progress=False)
    assert torch.load(tmp_path / "run" / "last.pt", weights_only=False)["step"] == 15


def test_a_kept_snapshot_is_compact_and_a_run_without_its_folder_resumes_from_it(cache, tmp_path):
    from dno.prior.train import KEPT_LOG_EVERY, REWARM, _lr

    takes = load_takes("train", cache)
    mcfg = ModelConfig(**{**TINY.to_dict(), "num_content": 2, "num_style": 1})
    cfg = TrainConfig(steps=60, batch=4, warmup=2, save_every=50, stop_at=50)
    keep = tmp_path / "kept" / "run.pt"
    train(tmp_path / "run", cfg, mcfg, takes, progress=False, keep=keep)
    full = torch.load(tmp_path / "run" / "last.pt", weights_only=False)
    kept = torch.load(keep, weights_only=False)
    assert "opt" not in kept and kept["step"] == 50 and len(kept["log"]) == 50 // KEPT_LOG_EVERY
    assert kept["log"][-1] == full["log"][KEPT_LOG_EVERY - 1]
    for part in ("model", "ema"):
        for k, v in full[part].items():
            if v.is_floating_point():
                assert kept[part][k].dtype == torch.float16 and torch.allclose(kept[part][k].float(), v, atol=1e-3), k
    scored = load_prior(keep)  # as bench.locomotion and bench.prior read it: its EMA
    for k, v in full["ema"].items():
        assert torch.equal(scored.model.state_dict()[k], v.half().float()), k
    # A new machine: the run folder is gone. The run resumes from the snapshot at its step, not from zero,
    # with new Adam moments whose lr warms up again over REWARM steps.
    resumed = train(tmp_path / "new", TrainConfig(**{**cfg.__dict__, "stop_at": 55}), mcfg, takes, progress=False,
                    keep=keep)
    state = torch.load(tmp_path / "new" / "last.pt", weights_only=False)
    assert state["step"] == 55 and resumed.info["train_steps"] == 55
    assert state["opt"]["param_groups"][0]["lr"] == pytest.approx(_lr(54, cfg) * 5 / REWARM)
    again = torch.load(keep, weights_only=False)
    assert again["step"] == 55 and [r["step"] for r in again["log"]] == [50]  # thinned by step, resumed or not
    # With its folder, the run resumes from last.pt (optimiser and all), whatever the snapshot says.
    torch.save({**kept, "step": 7}, keep)
    train(tmp_path / "new", TrainConfig(**{**cfg.__dict__, "stop_at": 56}), mcfg, takes, progress=False, keep=keep)
    assert torch.load(tmp_path / "new" / "last.pt", weights_only=False)["step"] == 56


def test_min_snr_weights_are_one_at_low_noise_and_fall_with_the_snr():
    from dno.prior.diffusion import ALPHA_BAR
    from dno.prior.train import snr_weights

    t = torch.tensor([0, 100, 500, 900, 999])
    assert torch.equal(snr_weights(t, 0.0), torch.ones(5))
    w = snr_weights(t, 5.0)
    ab = ALPHA_BAR[500]
    assert w[0] == 1.0 and w[1] == 1.0 and float(w[2]) == pytest.approx(float(ab / (1 - ab)) / 5.0)
    assert (w[1:].diff() < 0).all()
    floored = snr_weights(t, 5.0, floor=1.0)  # truncated SNR: the noisiest steps keep 1/γ
    assert torch.equal(floored[:2], w[:2]) and torch.allclose(floored[3:], torch.full((2,), 0.2))
    assert float(floored[2]) == pytest.approx(max(float(w[2]), 0.2))


def test_cond_drop_timestep_shift_size_and_thread_settings_reach_the_run(cache, tmp_path, monkeypatch):
    from dno.prior.train import main

    threads = torch.get_num_threads()
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # two runs side by side: the variable wins
    torch.set_num_threads(2)
    main(["--tiny", "--cache", str(cache), "--run-dir", str(tmp_path / "run"), "--steps", "2", "--batch", "2",
          "--warmup", "1", "--cond-drop", "0.5", "--timestep-shift", "8", "--width", "24", "--layers", "3",
          "--export", str(tmp_path / "p.pt")])
    used = torch.get_num_threads()
    torch.set_num_threads(threads)
    prior = load_prior(tmp_path / "p.pt")
    assert prior.model.cfg.cond_drop == 0.5 and prior.timestep_shift == 8.0 and used == 1
    assert (prior.model.cfg.width, prior.model.cfg.layers) == (24, 3)


# `python -m dno.prior.train ARGS` that also writes the EMA weights its rank trained to DIR/rank{RANK}.pt
RANK_RECORDER = textwrap.dedent("""
    import os, sys
    import torch
    import dno.prior.train as run

    trained = run.train

    def recording(*args, **kwargs):
        prior = trained(*args, **kwargs)
        torch.save(prior.model.state_dict(), os.path.join(sys.argv[1], f"rank{os.environ['RANK']}.pt"))
        return prior

    run.train = recording
    run.main(sys.argv[2:])
""")


def test_torchrun_two_processes_train_one_model(cache, tmp_path):
    script = tmp_path / "recorder.py"
    script.write_text(RANK_RECORDER)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29533",
           str(script), str(tmp_path), "--tiny", "--cache", str(cache), "--run-dir", str(tmp_path / "ddp"), "--steps",
           "6", "--batch", "4", "--warmup", "2", "--save-every", "3", "--export", str(tmp_path / "ddp.pt")]
    out = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    checkpoint = torch.load(tmp_path / "ddp" / "last.pt", weights_only=False)
    assert checkpoint["step"] == 6
    ranks = [torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1)]
    # The ranks draw different windows (their samplers are seeded by rank), yet after every step their
    # averaged gradients keep one model: both ranks' weights are bit for bit those rank 0 saved.
    for name, saved in checkpoint["ema"].items():
        assert torch.equal(ranks[0][name], saved) and torch.equal(ranks[1][name], saved), name
    torch.manual_seed(0)  # the run's seed: the weights it started from
    init = Denoiser(ModelConfig.from_dict(checkpoint["model_config"])).state_dict()
    assert any(not torch.equal(saved, init[k]) for k, saved in checkpoint["ema"].items())  # it trained
    exported = load_prior(tmp_path / "ddp.pt").model.state_dict()
    for name, saved in checkpoint["ema"].items():
        torch.testing.assert_close(exported[name].float(), saved.half().float())  # the export is fp16


def test_sample_cli_writes_bvh_and_npy(cache, tmp_path):
    from dno.motion.retarget import load_motion
    from dno.prior.sample import main as sample_main

    takes = load_takes("train", cache)
    mcfg = ModelConfig(**{**TINY.to_dict(), "num_content": 2, "num_style": 1})
    prior = train(tmp_path / "run", TrainConfig(steps=5, batch=4, warmup=2), mcfg, takes, progress=False)
    prior.save(tmp_path / "p.pt")
    sample_main(["--n", "2", "--frames", "48", "--ckpt", str(tmp_path / "p.pt"), "--content", "wave",
                 "--ddim-steps", "3", "--out", str(tmp_path / "out")])
    joints = np.load(tmp_path / "out" / "sample_0_00_joints.npy")
    feats = np.load(tmp_path / "out" / "sample_0_00_features.npy")
    assert joints.shape == (48, 22, 3) and feats.shape == (48, 263)
    # The BVH holds the same motion: re-importing it with the t2m map gives the joints back.
    back = load_motion(tmp_path / "out" / "sample_0_00.bvh", canonical=False)
    assert back.shape == joints.shape
    with pytest.raises(ValueError, match="unknown content"):
        sample_main(["--ckpt", str(tmp_path / "p.pt"), "--content", "moonwalk", "--out", str(tmp_path / "x")])


def test_a_foot_locking_prior_writes_locked_joints_with_their_own_features(cache, tmp_path):
    from dno.motion.footlock import lock_feet
    from dno.motion.placement import HEADING_SIGMA, canonicalize
    from dno.motion.representation import SLICES, features_to_joints_np
    from dno.prior.sample import main as sample_main

    takes = load_takes("train", cache)
    prior = train(tmp_path / "run", TrainConfig(steps=5, batch=4, warmup=2), TINY, takes, progress=False)
    prior.foot_lock = True
    prior.save(tmp_path / "p.pt", half=False)
    loaded = load_prior(tmp_path / "p.pt")
    assert loaded.foot_lock
    x = loaded.sample_features(2, 48, seed=0, ddim_steps=3)
    chain = loaded.to_joints(x).numpy()
    expected = lock_feet(chain, loaded.denormalize(x)[..., SLICES["contact"]].numpy())
    assert np.allclose(loaded.sample(2, 48, seed=0, ddim_steps=3), expected, atol=1e-6)
    assert np.array_equal(loaded.sample(2, 48, seed=0, ddim_steps=3, foot_lock=False), chain)
    args = ["--n", "2", "--frames", "48", "--ckpt", str(tmp_path / "p.pt"), "--ddim-steps", "3"]
    sample_main([*args, "--out", str(tmp_path / "locked")])
    sample_main([*args, "--no-foot-lock", "--out", str(tmp_path / "chain")])
    for out, want in (("locked", expected), ("chain", chain)):
        joints = np.load(tmp_path / out / "sample_0_01_joints.npy")
        feats = np.load(tmp_path / out / "sample_0_01_features.npy")
        assert np.allclose(joints, want[1], atol=1e-5)
        # the features are those joints' (placed as features place a motion: frame 0 at the origin, facing +Z)
        placed = joints if out == "chain" else canonicalize(joints, floor=False, sigma=HEADING_SIGMA)
        assert np.abs(features_to_joints_np(feats) - placed).max() < 1e-3


def test_exported_bvh_reimports_to_the_same_joints(tmp_path):
    from dno.motion.placement import canonicalize
    from dno.motion.retarget import load_motion
    from dno.prior.sample import write_motion_bvh

    joints = canonicalize(synth.motion(60, seed=5))
    write_motion_bvh(tmp_path / "m.bvh", joints, synth.offsets())
    back = load_motion(tmp_path / "m.bvh", canonical=False)
    assert np.abs(back - joints).max() < 1e-3  # metres: well inside 1 cm


def test_geo_signal_power_scales_the_geometric_terms_by_the_signal_level_and_leaves_the_feature_term(tiny_prior):
    from dno.prior.diffusion import ALPHA_BAR, NUM_TRAIN_STEPS
    from dno.prior.train import TrainConfig, losses

    prior = tiny_prior
    x0 = torch.randn(1, 24, 263, generator=torch.Generator().manual_seed(1))
    none = torch.zeros(1, dtype=torch.long)
    flat, faded = (losses(prior.model, prior, x0, none, none, TrainConfig(geo_signal_power=p),
                          torch.Generator().manual_seed(5)) for p in (0.0, 1.0))
    t = torch.randint(0, NUM_TRAIN_STEPS, (1,), generator=torch.Generator().manual_seed(5))
    ab = float(ALPHA_BAR[t])
    assert 0.0 < ab < 1.0 and faded["feat"] == flat["feat"]
    for k in ("pos", "vel", "acc", "foot"):
        assert float(faded[k]) == pytest.approx(float(flat[k]) * ab, rel=1e-5)


def test_window_cap_counts_a_costly_window_as_the_cap_and_leaves_the_others(tiny_prior):
    from dno.prior.train import TrainConfig, losses

    prior = tiny_prior
    gen = torch.Generator().manual_seed(2)
    x0 = torch.randn(2, 24, 263, generator=gen)
    x0[1] *= 6.0  # a window far from the rest: its loss is many times the first's
    none = torch.zeros(2, dtype=torch.long)

    def per_window(cap: float) -> list[float]:
        return [float(losses(prior.model, prior, x0[i : i + 1], none[:1], none[:1], TrainConfig(window_cap=cap),
                             torch.Generator().manual_seed(5))["total"]) for i in range(2)]

    free = per_window(0.0)
    cap = (free[0] + free[1]) / 2
    assert free[0] < cap < free[1]
    capped = per_window(cap)
    assert capped[0] == pytest.approx(free[0], rel=1e-6) and capped[1] == pytest.approx(cap, rel=1e-5)
    # a batch is the mean of its windows' (capped) losses, and the cap still passes gradient to the costly one
    pred = copy.deepcopy(prior.model).requires_grad_(True)
    both = losses(pred, prior, x0, none, none, TrainConfig(window_cap=cap), torch.Generator().manual_seed(5))
    assert float(both["total"].detach()) <= cap + 1e-4
    both["total"].backward()
    assert any(p.grad is not None and float(p.grad.abs().sum()) > 0 for p in pred.parameters())


def test_init_starts_a_new_run_from_a_prior_and_resume_wins_over_it(cache, tmp_path):
    takes = load_takes("train", cache)
    mcfg = ModelConfig(**{**TINY.to_dict(), "num_content": 2, "num_style": 1})
    cfg = TrainConfig(steps=3, batch=4, warmup=1, save_every=100)
    train(tmp_path / "a", cfg, mcfg, takes, progress=False).save(tmp_path / "a.pt", half=False)
    start = load_prior(tmp_path / "a.pt")
    # lr 0: the fine-tuning run's weights stay the init's, so any difference is a failure to load them.
    frozen = TrainConfig(**{**cfg.__dict__, "lr": 0.0})
    tuned = train(tmp_path / "b", frozen, ModelConfig(**{**mcfg.to_dict(), "width": 48}), takes, progress=False,
                  init=start)
    assert tuned.model.cfg == start.model.cfg  # the init's architecture, not the command line's
    for k, v in start.model.state_dict().items():
        assert torch.equal(tuned.model.state_dict()[k], v), k
    assert torch.equal(tuned.mean, start.mean) and torch.equal(tuned.std, start.std)
    state = torch.load(tmp_path / "b" / "last.pt", weights_only=False)
    assert state["step"] == 3
    # A run that has a checkpoint resumes it; the init is ignored.
    other = train(tmp_path / "c", cfg, mcfg, takes, progress=False)
    resumed = train(tmp_path / "b", TrainConfig(**{**frozen.__dict__, "steps": 4}), mcfg, takes, progress=False,
                    init=other)
    assert torch.load(tmp_path / "b" / "last.pt", weights_only=False)["step"] == 4
    for k, v in start.model.state_dict().items():
        assert torch.equal(resumed.model.state_dict()[k], v), k


def test_sampling_uses_the_priors_timestep_shift_and_decode_stays_even(cache, tmp_path):
    from dno.prior.diffusion import ddim_sample, ddim_timesteps

    takes = load_takes("train", cache)
    prior = train(tmp_path / "run", TrainConfig(steps=3, batch=4, warmup=1, save_every=100), TINY, takes,
                  progress=False)
    prior.timestep_shift = 8.0
    prior.save(tmp_path / "p.pt", half=False)
    loaded = load_prior(tmp_path / "p.pt")
    assert loaded.timestep_shift == 8.0 and loaded.sampling_timesteps(4) == [999, 953, 865, 0]
    z = torch.randn(2, 40, 263, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        shifted = ddim_sample(loaded.model, z, ddim_timesteps(4, shift=8.0))
        even = ddim_sample(loaded.model, z, ddim_timesteps(4))
        assert torch.equal(loaded.sample_features(2, 40, seed=5, ddim_steps=4), shifted)
        assert torch.equal(loaded.decode(z, 4), even) and not torch.equal(shifted, even)
    loaded.sample_steps = 6  # sampling's own step count; decode keeps ddim_steps
    loaded.save(tmp_path / "q.pt", half=False)
    again = load_prior(tmp_path / "q.pt")
    assert again.sample_steps == 6 and again.sampling_timesteps() == ddim_timesteps(6, shift=8.0)
    assert again.sampling_timesteps(4) == [999, 953, 865, 0] and again.ddim_steps == loaded.ddim_steps


def test_a_fine_tunes_ema_starts_at_the_init_and_moves_by_one_minus_decay(cache, tmp_path):
    takes = load_takes("train", cache)
    cfg = TrainConfig(steps=1, batch=4, warmup=1, save_every=100, ema=0.9, train_step_shift=8.0)
    start = train(tmp_path / "a", cfg, TINY, takes, progress=False)
    tuned = train(tmp_path / "b", cfg, TINY, takes, progress=False, init=start)
    raw = torch.load(tmp_path / "b" / "last.pt", weights_only=False)["model"]
    for k, v in start.model.state_dict().items():
        assert torch.allclose(tuned.model.state_dict()[k], 0.9 * v + 0.1 * raw[k], atol=1e-6), k
    # Resumed without --init, the run is still a fine-tune: the full decay, no warm-up (0.1 at step 0).
    resumed = train(tmp_path / "b", TrainConfig(**{**cfg.__dict__, "steps": 2}), TINY, takes, progress=False)
    state = torch.load(tmp_path / "b" / "last.pt", weights_only=False)
    assert state["fine_tune"] and not torch.load(tmp_path / "a" / "last.pt", weights_only=False)["fine_tune"]
    for k, v in tuned.model.state_dict().items():
        assert torch.allclose(resumed.model.state_dict()[k], 0.9 * v + 0.1 * state["model"][k], atol=1e-6), k


def test_contact_still_is_the_feet_speed_where_the_motion_itself_marks_contact(tiny_prior):
    from dno.motion.representation import SLICES
    from dno.motion.skeleton import FOOT_JOINTS
    from dno.prior.train import TrainConfig, contact_still, losses

    prior = tiny_prior
    feats = torch.from_numpy(joints_to_features(synth.motion(30, seed=1), synth.offsets())).float()[None]
    x = prior.normalize(feats)
    joints = prior.to_joints(x)
    vel = joints[:, 1:] - joints[:, :-1]
    speed2 = vel[:, :, list(FOOT_JOINTS)].square().sum(-1)  # (1, F-1, 4)
    flags = feats[:, :-1, SLICES["contact"]].clamp(0, 1)
    want = float((speed2 * flags).mean() / 0.01**2)
    assert want > 0 and float(contact_still(prior, x)) == pytest.approx(want, rel=1e-5)
    assert contact_still(prior, x.repeat(3, 1, 1), per_sample=True).shape == (3,)
    off = feats.clone()
    off[..., SLICES["contact"]] = 0.0  # nothing in contact: nothing to keep still
    assert float(contact_still(prior, prior.normalize(off))) == pytest.approx(0.0, abs=1e-6)
    none = torch.zeros(1, dtype=torch.long)
    without, with_term = (losses(prior.model, prior, x, none, none, TrainConfig(w_contact_still=w),
                                 torch.Generator().manual_seed(5)) for w in (0.0, 2.0))
    assert "contact_still" not in without and float(with_term["contact_still"]) > 0
    assert float(with_term["total"]) == pytest.approx(float(without["total"]) + float(with_term["contact_still"]),
                                                      rel=1e-5)


def test_a_fine_tune_takes_its_own_label_dropout_and_keeps_it_when_resumed(cache, tmp_path):
    takes = load_takes("train", cache)
    labelled = ModelConfig(**{**TINY.to_dict(), "num_content": 2, "num_style": 1})
    cfg = TrainConfig(steps=2, batch=2, warmup=1, save_every=100)
    start = train(tmp_path / "a", cfg, labelled, takes, progress=False)
    assert start.model.cfg.cond_drop == ModelConfig.cond_drop
    same = train(tmp_path / "b", cfg, labelled, takes, progress=False, init=start)
    assert same.model.cfg.cond_drop == ModelConfig.cond_drop  # the init's, when none is asked for
    tuned = train(tmp_path / "c", TrainConfig(**{**cfg.__dict__, "stop_at": 1}), labelled, takes, progress=False,
                  init=start, cond_drop=0.5)
    assert tuned.model.cfg.cond_drop == 0.5
    for k, v in start.model.state_dict().items():  # the weights are the init's (EMA from them)
        assert v.shape == tuned.model.state_dict()[k].shape
    resumed = train(tmp_path / "c", cfg, labelled, takes, progress=False)
    assert resumed.model.cfg.cond_drop == 0.5


def test_a_resumed_run_keeps_its_own_architecture(cache, tmp_path):
    takes = load_takes("train", cache)
    adaln = ModelConfig(**{**TINY.to_dict(), "num_content": 2, "num_style": 1, "conditioning": "adaln"})
    cfg = TrainConfig(steps=4, batch=2, warmup=1, save_every=100, stop_at=2)
    train(tmp_path / "run", cfg, adaln, takes, progress=False)
    token = ModelConfig(**{**adaln.to_dict(), "conditioning": "token"})  # what a new run would build
    prior = train(tmp_path / "run", TrainConfig(**{**cfg.__dict__, "stop_at": 0}), token, takes, progress=False)
    assert prior.model.cfg.conditioning == "adaln"
    assert torch.load(tmp_path / "run" / "last.pt", weights_only=False)["step"] == 4


def test_foot_height_term_is_the_feet_heights_error_in_centimetres(tiny_prior):
    from dno.motion.skeleton import FOOT_JOINTS
    from dno.prior.train import TrainConfig, losses

    prior, preds = tiny_prior, []

    def recording(x, t, content=None, style=None):  # the model, keeping the prediction it makes
        preds.append(prior.model(x, t, content, style))
        return preds[-1]

    recording.cfg = prior.model.cfg
    x0 = torch.randn(1, 24, 263, generator=torch.Generator().manual_seed(1))
    none = torch.zeros(1, dtype=torch.long)
    off = losses(recording, prior, x0, none, none, TrainConfig(), torch.Generator().manual_seed(5))
    on = losses(recording, prior, x0, none, none, TrainConfig(w_foot_y=2.0), torch.Generator().manual_seed(5))
    assert "foot_y" not in off and on["pos"] == off["pos"]
    torch.testing.assert_close(preds[0], preds[1])  # the same draw, the same prediction
    feet = list(FOOT_JOINTS)
    err = (prior.to_joints(preds[1])[..., feet, 1] - prior.to_joints(x0)[..., feet, 1]).square().mean()
    assert float(on["foot_y"]) == pytest.approx(2.0 * float(err) / 0.01**2, rel=1e-5)
    assert float(on["total"]) == pytest.approx(float(off["total"]) + float(on["foot_y"]), rel=1e-5)


def test_feat_bias_divides_the_root_and_contact_std_only():
    from dno.motion.representation import SLICES
    from dno.prior.prior import BIAS_GROUPS, feature_stats

    rng = np.random.default_rng(0)
    feats = [rng.normal(size=(50, 263)).astype(np.float32) for _ in range(2)]
    _, plain = feature_stats(feats)
    _, biased = feature_stats(feats, feat_bias=5.0)
    ratio = plain / biased
    biased_cols = np.zeros(263, dtype=bool)
    for name in BIAS_GROUPS:
        biased_cols[SLICES[name]] = True
    assert np.allclose(ratio[biased_cols], 5.0) and np.allclose(ratio[~biased_cols], 1.0)


def test_a_rescaled_prior_maps_the_same_motion_to_the_same_x0(tiny_prior_of):
    from dno.prior.prior import bias_scale, rescaled

    prior = tiny_prior_of(3)
    new = rescaled(prior, bias_scale(5.0))
    feats = prior.denormalize(torch.randn(2, 40, 263))
    t = torch.tensor([0, 0])
    old_x0 = prior.denormalize(prior.model(prior.normalize(feats), t))
    new_x0 = new.denormalize(new.model(new.normalize(feats), t))
    assert torch.allclose(old_x0, new_x0, atol=1e-4)
    assert torch.equal(prior.std / new.std == 5.0, torch.as_tensor(bias_scale(5.0)) == 5.0)


def test_repeated_contents_are_drawn_that_many_times_as_often(cache):
    takes = load_takes("train", cache)
    more = takes.repeated({"walk": 3})
    assert len(more.features) == 4 * 3 + 4 and (more.content == 1).sum() == 12
    assert more.features[0] is takes.features[0]  # shared, not copied
    rng = np.random.default_rng(0)
    drawn = [int(more.content[i]) for _ in range(200)
             for i in draw_windows(more.features, more.lengths(), 8, 40, rng)[1]]
    walk_share = np.mean(np.array(drawn) == 1)
    base_share = takes.lengths()[takes.content == 1].sum() / takes.lengths().sum()  # about windows' share
    assert walk_share > base_share + 0.2
    with pytest.raises(ValueError, match="choose from"):
        takes.repeated({"moonwalk": 2})
    with pytest.raises(ValueError, match=">= 1"):
        takes.repeated({"walk": 0})


def test_content_repeat_option_reads_content_equals_count():
    from dno.prior.train import content_repeats

    assert content_repeats(["walk=3", "run=2"]) == {"walk": 3, "run": 2}
    with pytest.raises(SystemExit, match="CONTENT=K"):
        content_repeats(["walk"])
