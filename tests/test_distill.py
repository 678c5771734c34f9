"""Distillation of the sampler into a one-call student, on the tiny prior: pairs are cached and
resumable, a few steps bring the student nearer the chain, training resumes to the same weights,
and the student is a Prior's one-call decode (and DNO's)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from dno.optim.criteria import JointTarget
from dno.optim.optimize import DNO, DNOConfig
from dno.prior.diffusion import ddim_sample, ddim_timesteps
from dno.prior.distill import (
    PAIR_SEED,
    DistillConfig,
    StudentRun,
    attach_student,
    latents,
    load_pairs,
    make_pairs,
    train_student,
    validation_error,
)
from dno.prior.prior import load_prior

CFG = DistillConfig(pairs=12, pair_batch=4, lengths=(24, 32), val_chunks=1, teacher_steps=4, steps=12, batch=4,
                    lr=2e-3, warmup=1, save_every=4, snapshot_every=6)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, tiny_prior):
    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("student")
    make_pairs(run, tiny_prior, CFG, log=lambda line: None)
    return run


def test_pairs_are_the_teachers_chain_and_resume(run_dir, tiny_prior):
    chunks = sorted((run_dir / "pairs").glob("chunk_*.npz"))
    assert [p.name for p in chunks] == ["chunk_0000.npz", "chunk_0001.npz", "chunk_0002.npz"]
    pairs = load_pairs(run_dir, replace(CFG, target="chain"), range(1))
    assert list(pairs) == [24] and pairs[24].z.shape == (4, 24, 263)
    assert torch.equal(pairs[24].z, latents(PAIR_SEED, 4, 24))
    with torch.no_grad():  # chunk 0's targets are the teacher's 4-step shift-2 chain on chunk 0's latents
        chain = ddim_sample(tiny_prior.model, pairs[24].z, ddim_timesteps(4, shift=2.0))
    torch.testing.assert_close(pairs[24].target.float(), chain, atol=2e-3, rtol=1e-2)
    stamp = chunks[0].stat().st_mtime_ns
    written = []
    make_pairs(run_dir, tiny_prior, CFG, log=written.append)
    assert written == [] and chunks[0].stat().st_mtime_ns == stamp  # nothing is made twice


def test_shards_of_the_pairs_make_the_same_chunks_between_them(run_dir, tiny_prior, tmp_path):
    make_pairs(tmp_path, tiny_prior, CFG, log=lambda line: None, shard=(1, 2))
    assert [p.name for p in sorted((tmp_path / "pairs").glob("chunk_*"))] == ["chunk_0001.npz"]
    make_pairs(tmp_path, tiny_prior, CFG, log=lambda line: None, shard=(0, 2))
    for k in range(3):
        with np.load(tmp_path / "pairs" / f"chunk_{k:04d}.npz") as a, \
                np.load(run_dir / "pairs" / f"chunk_{k:04d}.npz") as b:
            assert np.array_equal(a["chain"], b["chain"]) and int(a["seed"]) == int(b["seed"])


def test_steps_reduce_the_error_and_resume_to_the_same_weights(run_dir, tiny_prior, tmp_path):
    train = load_pairs(run_dir, CFG, range(CFG.chunks - CFG.val_chunks))
    before = validation_error(tiny_prior, tiny_prior.model, train, CFG)
    whole = train_student(run_dir, tiny_prior, CFG, log=lambda line: None)
    after = validation_error(tiny_prior, whole.student.eval(), train, CFG)
    assert after["val_feat"] < 0.9 * before["val_feat"]
    assert after["val_joint_cm"] < before["val_joint_cm"]

    # the same run in two sittings: stopped at step 6, resumed from last.pt to step 12
    split = tmp_path / "split"
    (split / "pairs").mkdir(parents=True)
    for chunk in (run_dir / "pairs").glob("chunk_*.npz"):
        (split / "pairs" / chunk.name).write_bytes(chunk.read_bytes())
    first = train_student(split, tiny_prior, replace(CFG, stop_at=6), log=lambda line: None)
    assert first.step == 6 and (split / "student_00006.pt").exists()
    resumed = train_student(split, tiny_prior, CFG, log=lambda line: None)
    assert resumed.step == 12 and len(resumed.log) == 12
    for a, b in zip(whole.ema.state_dict().values(), resumed.ema.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)


def test_the_student_decodes_in_one_call_and_dno_optimises_through_it(run_dir, tiny_prior, tmp_path):
    prior = attach_student(replace(tiny_prior), run_dir / "student_00006.pt")
    prior.save(tmp_path / "with_student.pt")
    loaded = load_prior(tmp_path / "with_student.pt")
    assert loaded.student is not None and loaded.student_t == 999
    calls = {"student": 0, "teacher": 0}
    loaded.student.register_forward_hook(lambda *a: calls.__setitem__("student", calls["student"] + 1))
    loaded.model.register_forward_hook(lambda *a: calls.__setitem__("teacher", calls["teacher"] + 1))
    z = latents(0, 2, 24)
    x = loaded.decode(z, steps=10, student=True)
    assert x.shape == (2, 24, 263) and calls == {"student": 1, "teacher": 0}
    # fp16 weights in the file: the same map as the snapshot's to half precision
    torch.testing.assert_close(x, prior.decode(z, student=True), atol=1e-5, rtol=1e-5)

    with torch.no_grad():
        start = loaded.to_joints(x).numpy()
    target = JointTarget.at(24, [(12, 21, tuple(start[0, 12, 21] + [0.2, 0.0, 0.0]))])
    dno = DNO(loaded, target, z[:1], DNOConfig(steps=5, warmup=0, student=True))
    calls.update(student=0)
    losses = [float(dno.step().terms["criterion"][0]) for _ in range(5)]
    assert calls == {"student": 5, "teacher": 0} and losses[-1] < losses[0]
    with pytest.raises(ValueError, match="no student"):
        replace(tiny_prior).decode(z, student=True)


def test_the_two_call_chain_is_the_students_call_then_the_teachers(run_dir, tiny_prior, tmp_path):
    prior = attach_student(replace(tiny_prior), run_dir / "student_00006.pt", refine_t=400)
    assert prior.student_timesteps() == [999, 400]
    prior.save(tmp_path / "two_call.pt")
    loaded = load_prior(tmp_path / "two_call.pt")
    assert loaded.student_refine_t == 400
    calls = {"student": 0, "teacher": 0}
    loaded.student.register_forward_hook(lambda *a: calls.__setitem__("student", calls["student"] + 1))
    loaded.model.register_forward_hook(lambda *a: calls.__setitem__("teacher", calls["teacher"] + 1))
    z = latents(1, 2, 24)
    x = loaded.decode(z, student=True)
    assert calls == {"student": 1, "teacher": 1}
    with torch.no_grad():  # the student's motion noised back to step 400 along its own DDIM direction
        from dno.prior.diffusion import ALPHA_BAR, ddim_step

        first = loaded.student(z, torch.full((2,), 999))
        x_t = ddim_step(z, first, ALPHA_BAR[999].float(), ALPHA_BAR[400].float())
        want = loaded.model(x_t, torch.full((2,), 400))
    torch.testing.assert_close(x, want)
    assert not torch.allclose(x, first, atol=1e-3)
    one_call = attach_student(replace(tiny_prior), tmp_path / "two_call.pt", refine_t=0)
    assert one_call.student_timesteps() == [999]
    torch.testing.assert_close(one_call.decode(z, student=True), first, atol=1e-5, rtol=1e-5)
    target = JointTarget.at(24, [(12, 21, (0.2, 0.9, 0.0))])
    dno = DNO(loaded, target, z[:1], DNOConfig(steps=2, warmup=0, student=True))
    calls.update(student=0, teacher=0)
    dno.step()
    assert calls == {"student": 1, "teacher": 1}


def test_the_shipped_prior_carries_the_shipped_student_and_its_two_call_chain():
    from dno.prior.prior import ASSET, STUDENT_ASSET

    prior = load_prior()
    assert STUDENT_ASSET.exists() and prior.student is not None
    assert prior.student_timesteps() == [999, 100]
    assert load_prior(ASSET).student_timesteps() == [999, 100]  # named, the shipped file gets it too


def test_training_the_two_call_chain_regresses_its_output_and_snapshots_carry_it(run_dir, tiny_prior, tmp_path):
    from dno.prior.distill import chain_call

    cfg = replace(CFG, refine_t=400, steps=4, save_every=2, snapshot_every=4)
    split = tmp_path / "two"
    (split / "pairs").mkdir(parents=True)
    for chunk in (run_dir / "pairs").glob("chunk_*.npz"):
        (split / "pairs" / chunk.name).write_bytes(chunk.read_bytes())
    run = train_student(split, tiny_prior, cfg, log=lambda line: None)
    prior = attach_student(replace(tiny_prior), split / "student_00004.pt")
    assert prior.student_refine_t == 400
    z = latents(2, 2, 24)
    with torch.no_grad():
        want = chain_call(tiny_prior, run.ema, z, cfg)
    torch.testing.assert_close(prior.decode(z, student=True), want, atol=2e-3, rtol=1e-2)
    assert not torch.allclose(want, chain_call(tiny_prior, run.ema, z, replace(cfg, refine_t=0)), atol=1e-3)


def test_the_kinetic_profile_is_fid_ks_quantities_and_its_term_trains():
    from dno.evaluation.metrics import jitter, kinetic_features
    from dno.prior.distill import kinetic_profile

    joints = np.random.default_rng(0).normal(size=(3, 40, 22, 3)).cumsum(1) * 0.01
    energy = kinetic_features(joints).reshape(3, 22, 3)
    profile = kinetic_profile(torch.from_numpy(joints)).numpy()
    np.testing.assert_allclose(0.5 * profile[..., :2] ** 2, energy[..., :2], atol=1e-7)  # speeds of the energies
    np.testing.assert_allclose(profile[..., 2], energy[..., 2], atol=1e-7)
    assert abs(profile[..., 3].mean() - jitter(joints)) < 1e-6 * jitter(joints)  # the jerk: jitter's, per joint
    still = torch.zeros(1, 10, 22, 3, requires_grad=True)  # a still pose: finite gradients, zero profile
    kinetic_profile(still).sum().backward()
    assert torch.isfinite(still.grad).all() and float(kinetic_profile(still.detach()).max()) < 1e-3


def test_a_run_can_start_from_another_student_with_the_kinetic_term(run_dir, tiny_prior, tmp_path):
    cfg = replace(CFG, steps=2, w_kinetic=1.0)
    other = StudentRun.start(tiny_prior, cfg, tmp_path / "none.pt")
    with torch.no_grad():  # another student: the teacher's weights, moved
        for w in other.ema.parameters():
            w.add_(0.01 * torch.randn_like(w))
    first = tmp_path / "other.pt"
    other.snapshot(first, cfg)
    logged = []
    run = StudentRun.start(tiny_prior, cfg, tmp_path / "none.pt", init=first)
    expected = attach_student(replace(tiny_prior), first).student.state_dict()
    for a, b in zip(run.student.state_dict().values(), expected.values(), strict=True):
        torch.testing.assert_close(a, b)  # starts as the init, not as the teacher
    trained = train_student(tmp_path / "kin", tiny_prior, cfg, log=logged.append, init=first, pairs_dir=run_dir)
    assert trained.step == 2 and "kinetic" in trained.log[-1] and trained.log[-1]["kinetic"] > 0
    assert "the student of" in logged[0] and not (tmp_path / "kin" / "pairs").exists()


def test_a_shipped_student_carries_its_second_call_and_decodes_as_its_snapshot(run_dir, tiny_prior, tmp_path):
    from dno.prior.distill import ship_student

    snapshot = tmp_path / "snap.pt"
    StudentRun.start(tiny_prior, CFG, tmp_path / "none.pt").snapshot(snapshot, CFG)
    ship_student(tiny_prior, snapshot, tmp_path / "shipped.pt", refine_t=100)
    shipped = attach_student(replace(tiny_prior), tmp_path / "shipped.pt")
    assert shipped.student_timesteps() == [999, 100] and shipped.info["student"]["step"] == 0
    z = latents(3, 2, 24)
    direct = attach_student(replace(tiny_prior), snapshot, refine_t=100)
    torch.testing.assert_close(shipped.decode(z, student=True), direct.decode(z, student=True), atol=1e-5, rtol=1e-5)
