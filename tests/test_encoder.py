"""The student's encoder (dno.prior.encoder) on the tiny prior: a few steps bring the chain's motion of E(x) nearer
held-out windows, training resumes to the same weights, the shipped file is tied to its student, and an import's
fit through the student starts from the encoder's latent when it decodes closest."""

from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from dno.motion.representation import joints_to_features
from dno.prior.data import write_cache
from dno.prior.encoder import EncoderConfig, attach_encoder, ship_encoder, train_encoder, validation_error
from dno.prior.encoder import validation_windows as windows_of
from dno.prior.prior import STUDENT_ENCODER_ASSET, encode, fingerprint, load_prior
from tests import synth

CFG = EncoderConfig(steps=16, batch=4, cycle_batch=2, lr=2e-3, warmup=1, save_every=4, val_every=8, val_windows=4,
                    max_frames=48, val_frames=48)


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    """Synthetic takes (no mocap needed): 6 train, 2 val, longer than the windows (48 frames: the tiny prior's 64)."""
    path = tmp_path_factory.mktemp("cache") / "synth.npz"
    lengths = [60, 70, 64, 55, 80, 66, 62, 58]
    feats = [joints_to_features(synth.motion(n, seed=i), synth.offsets()) for i, n in enumerate(lengths)]
    write_cache(path, feats, [(i < 6, 1, 1, f"take{i}") for i in range(len(lengths))], ["walk"], ["normal"],
                synth.offsets())
    return path


@pytest.fixture(scope="module")
def prior(tiny_prior):
    """The tiny prior with a student (its own denoiser, called once at step 999)."""
    torch.set_num_threads(1)
    return replace(tiny_prior, student=copy.deepcopy(tiny_prior.model), student_t=999, student_refine_t=0)


def test_steps_bring_the_chain_nearer_held_out_windows_and_resume_to_the_same_weights(prior, cache, tmp_path):
    val = windows_of(cache, CFG.val_windows, CFG.val_frames)
    start = validation_error(prior, copy.deepcopy(prior.model), val)["val_joint_cm"]
    whole = train_encoder(tmp_path / "a", prior, CFG, lambda line: None, cache)
    assert validation_error(prior, whole, val)["val_joint_cm"] < start
    # Stopped at step 8 and resumed: the same batches, the same weights.
    train_encoder(tmp_path / "b", prior, replace(CFG, stop_at=8), lambda line: None, cache)
    assert torch.load(tmp_path / "b" / "last.pt", weights_only=False)["step"] == 8
    resumed = train_encoder(tmp_path / "b", prior, CFG, lambda line: None, cache)
    for (name, a), b in zip(whole.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.allclose(a, b, atol=1e-6), name
    log = torch.load(tmp_path / "a" / "last.pt", weights_only=False)["log"]
    assert len(log) == 16 and {"cycle", "decorr", "std", "pos", "val_joint_cm", "val_decorr"} <= set(log[7])
    assert "val_joint_cm" not in log[6]


def test_the_shipped_encoder_is_tied_to_its_student(prior, cache, tmp_path):
    train_encoder(tmp_path / "run", prior, replace(CFG, steps=2), lambda line: None, cache)
    ship_encoder(tmp_path / "run" / "last.pt", tmp_path / "enc.pt")
    shipped = torch.load(tmp_path / "enc.pt", weights_only=False)
    assert shipped["student_fingerprint"] == fingerprint(prior.student) and shipped["step"] == 2
    assert all(v.dtype == torch.float16 for v in shipped["encoder"].values() if v.is_floating_point())
    attached = attach_encoder(copy.copy(prior), tmp_path / "enc.pt")
    x = prior.normalize(windows_of(cache, 2, 48))
    eps = torch.randn(x.shape, generator=torch.Generator().manual_seed(0))
    ema = torch.load(tmp_path / "run" / "last.pt", weights_only=False)["ema"]
    reference = copy.deepcopy(prior.model)
    reference.load_state_dict({k: v.half().float() for k, v in ema.items()})
    assert torch.allclose(encode(attached.student_encoder, x, eps), encode(reference, x, eps), atol=1e-5)
    other = replace(prior, student=copy.deepcopy(prior.model))
    with torch.no_grad():
        next(other.student.parameters()).add_(0.01)
    with pytest.raises(ValueError, match="another student"):
        attach_encoder(other, tmp_path / "enc.pt")
    with pytest.raises(ValueError, match="train one for it"):
        attach_encoder(replace(prior, student=None), tmp_path / "enc.pt")
    from_run = attach_encoder(copy.copy(prior), tmp_path / "run" / "last.pt").student_encoder  # its EMA
    assert torch.allclose(encode(from_run, x, eps), encode(reference, x, eps), atol=1e-2)
    torch.save({**shipped, "encoder_t": 0}, tmp_path / "old.pt")  # an encoder of another design
    with pytest.raises(ValueError, match="encodes at step 0"):
        attach_encoder(copy.copy(prior), tmp_path / "old.pt")
    prior.save(tmp_path / "prior.pt")
    with pytest.raises(ValueError, match="holds no encoder"):
        attach_encoder(copy.copy(prior), tmp_path / "prior.pt")


def test_an_import_through_the_student_starts_where_its_encoder_decodes_closest(prior, cache, tmp_path):
    from dno.optim import tasks
    from editing import Settings
    from editing.problems import decode, fit_start

    encoder = train_encoder(tmp_path / "run", prior, replace(CFG, steps=8), lambda line: None, cache)
    joints = prior.to_joints(prior.normalize(windows_of(cache, 1, 48)))[0].numpy()
    settings = Settings(student=True)
    assert tasks.encode_student(prior, joints[None]) is None
    with_encoder = replace(prior, student_encoder=encoder)
    encoded = tasks.encode_student(with_encoder, joints[None])[0].numpy()

    def error(z):
        return float(np.linalg.norm(decode(with_encoder, z, settings).joints - joints, axis=-1).mean())

    others = (tasks.invert(prior, joints[None], settings.ddim_steps)[0].numpy(),
              tasks.random_latent(1, 48, 0)[0].numpy())
    start = fit_start(with_encoder, joints, settings)
    assert error(start) == pytest.approx(min(error(z) for z in (*others, encoded)))
    assert np.array_equal(fit_start(with_encoder, joints, Settings()), fit_start(prior, joints, Settings()))


@pytest.mark.skipif(not STUDENT_ENCODER_ASSET.exists(), reason="no shipped student encoder")
def test_the_shipped_encoder_belongs_to_the_shipped_student():
    prior = load_prior()
    assert prior.student_encoder is not None  # a student shipped again without its encoder would warn here


def test_another_student_drops_the_encoder_and_the_option_attaches_or_drops_one(prior, cache, tmp_path):
    from dno.prior.distill import attach_student
    from dno.prior.prior import student_state
    from dno.prior.student_option import use_student

    train_encoder(tmp_path / "run", prior, replace(CFG, steps=2), lambda line: None, cache)
    ship_encoder(tmp_path / "run" / "last.pt", tmp_path / "enc.pt")
    torch.save(student_state(prior.student, 999), tmp_path / "same.pt")
    other = copy.deepcopy(prior.student)
    with torch.no_grad():
        next(other.parameters()).add_(0.01)
    torch.save(student_state(other, 999), tmp_path / "other.pt")
    with_encoder = attach_encoder(copy.copy(prior), tmp_path / "enc.pt")
    assert attach_student(copy.copy(with_encoder), tmp_path / "same.pt").student_encoder is not None
    assert attach_student(copy.copy(with_encoder), tmp_path / "other.pt").student_encoder is None
    p = copy.copy(prior)
    assert use_student(p, "", None, encoder=str(tmp_path / "enc.pt")) and p.student_encoder is not None
    assert use_student(p, "", None, encoder="none") and p.student_encoder is None
