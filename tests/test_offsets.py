"""dno.optim.offsets: smooth offsets that bring an observed motion's slow part back onto another motion."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from dno.evaluation.metrics import foot_skating_ratio
from dno.motion.skeleton import FOOT_JOINTS, PARENTS
from dno.optim.offsets import FALLBACK_SIGMA, OffsetFit, fit_offsets, noise_level, solve_offsets
from tests import synth

F = 60


@pytest.fixture(scope="module")
def clean() -> np.ndarray:
    return np.stack([synth.motion(F, s) for s in (0, 1)]).astype(np.float32)


def _err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b, axis=-1).mean())


def _bones(j: np.ndarray) -> np.ndarray:
    return np.linalg.norm(j[:, :, 1:] - j[:, :, list(PARENTS[1:])], axis=-1)


def test_a_shifted_motion_is_brought_back_and_the_noise_is_not(clean, one_torch_thread):
    rng = np.random.default_rng(0)
    noisy = clean + rng.normal(0, 0.05, clean.shape).astype(np.float32)
    away = clean + np.array([0.3, 0.0, -0.2], np.float32)  # the "prior's motion": the right shape, 36 cm off
    off = fit_offsets(away, noisy, OffsetFit(discrepancy=0.0))  # (this synthetic walk glides: its planted
    assert off.shape == clean.shape and off.dtype == np.float32  # feet part from the input more than its noise)
    assert _err(away + off, clean) < 0.5 * _err(noisy, clean)  # the place comes back, most of the noise does not
    start = fit_offsets(away, noisy, OffsetFit(steps=0))
    assert _err(away + off, clean) < _err(away + start, clean) + 0.01  # the fit keeps about the smoothed start


def test_the_offsets_keep_bone_lengths_and_do_not_slide_a_planted_foot(one_torch_thread):
    still = synth.still(F)[None].astype(np.float32)
    still[..., 1] -= still[..., list(FOOT_JOINTS), 1].min()  # both feet on the floor
    drift = np.linspace(0, 2.0, F, dtype=np.float32)[None, :, None, None] * np.array([1.0, 0, 0], np.float32)
    observed = still + drift  # a stand that slides 2 m over 3 s: every foot on the floor skates
    assert foot_skating_ratio(observed) > 0.9
    keep = OffsetFit(fallback=0.0)  # (2 m of sliding is far more than a planted foot's fit keeps to: never smoothed)
    loose = still + fit_offsets(still, observed, replace(keep, feet=0.0))
    held = still + fit_offsets(still, observed, keep)
    assert foot_skating_ratio(held) < foot_skating_ratio(loose)
    feet = list(FOOT_JOINTS)
    slide = lambda j: np.abs(np.diff(j[0, :, feet][..., [0, 2]], axis=1)).sum()  # noqa: E731
    assert slide(held) < 0.7 * slide(loose)
    stretch = lambda j: np.abs(_bones(j) - _bones(still)).max()  # noqa: E731
    free = still + fit_offsets(still, observed, replace(keep, bones=0.0))
    assert stretch(held) < 0.05 and stretch(held) < 0.3 * stretch(free)  # a held foot under a body moving 2 m
    assert held[0, :, feet, 1].min() > -0.02  # held over the floor, not pushed through it


def test_the_noise_is_measured_and_lighter_noise_gives_offsets_that_follow_the_input_closer(clean, one_torch_thread):
    rng = np.random.default_rng(1)
    assert noise_level(clean).max() < 0.015  # a smooth motion reads as little noise (this synthetic one moves faster
    for s in (0.02, 0.05):  # than captured ones, its swinging joints' own curvature reads as about 1 cm)
        noisy = clean + rng.normal(0, s, clean.shape).astype(np.float32)
        np.testing.assert_allclose(noise_level(noisy), s, rtol=0.2)  # (the motion's own ~1 cm adds in quadrature)
    light = clean + rng.normal(0, 0.01, clean.shape).astype(np.float32)
    blurred = gaussian_filter1d(clean, 4.0, axis=1, mode="nearest")  # the "prior's motion": its detail missing
    adaptive = blurred + fit_offsets(blurred, light)
    as_if_heavy = blurred + fit_offsets(blurred, light, OffsetFit(noise=0.05))
    assert _err(adaptive, clean) < _err(as_if_heavy, clean)


def test_noise_larger_on_some_joints_and_across_the_bone_is_measured_at_its_rms(clean):
    """A capture's jitter sits in its solved rotations: each joint moves more or less, and mostly across its bone."""
    rng = np.random.default_rng(4)
    scale = np.linspace(0.005, 0.06, 22)  # m: the extremities far noisier than the pelvis
    axis = rng.integers(0, 3, 22)
    noise = np.zeros(clean.shape, np.float32)
    for j in range(22):
        noise[:, :, j, axis[j]] = rng.normal(0, scale[j], clean.shape[:2])
    rms = float(np.sqrt(np.mean(noise**2)))
    np.testing.assert_allclose(noise_level(clean + noise), rms, rtol=0.2)
    d2 = np.diff(clean + noise, 2, axis=1)
    pooled = np.median(np.abs(d2), axis=(1, 2, 3)) / (0.6745 * np.sqrt(6.0))  # one median over all: reads it low
    assert pooled.max() < 0.6 * rms


def test_a_motion_farther_from_the_input_than_its_noise_gets_offsets_that_follow_the_input_closer(clean,
                                                                                                 one_torch_thread):
    rng = np.random.default_rng(2)
    noisy = clean + rng.normal(0, 0.05, clean.shape).astype(np.float32)
    wrong = clean.copy()
    wrong[:, :, 15:] += 0.25 * np.sin(np.arange(F) / 2.0)[None, :, None, None].astype(np.float32)  # arms and head:
    plain = wrong + fit_offsets(wrong, noisy, OffsetFit(discrepancy=0.0, fallback=0.0))  # a 2 Hz swing the input
    held = wrong + fit_offsets(wrong, noisy, OffsetFit(fallback=0.0))  # does not have (the refits, not the fallback)
    rms = lambda a: float(np.sqrt(np.mean((a - noisy) ** 2)))  # noqa: E731
    assert rms(plain) > 1.1 * 0.05 and rms(held) < rms(plain)
    assert _err(held, clean) < _err(plain, clean)


def test_a_motion_the_prior_cannot_make_comes_back_smoothed(clean, one_torch_thread):
    rng = np.random.default_rng(3)
    noisy = clean + rng.normal(0, 0.03, clean.shape).astype(np.float32)
    other = np.roll(clean, 17, axis=1)  # a motion of the right kind that is not this one: no smooth offset fixes it
    near = clean + np.array([0.3, 0.0, -0.2], np.float32)  # one that is, 36 cm off
    fit = OffsetFit(feet=0.0)  # (this synthetic walk glides: planting its feet parts them from the input)
    offsets, smoothed = solve_offsets(np.concatenate([other, near]), np.concatenate([noisy, noisy]), fit)
    assert smoothed.tolist() == [True, True, False, False]
    expected = gaussian_filter1d(noisy, FALLBACK_SIGMA, axis=1, mode="nearest")
    np.testing.assert_allclose(other + offsets[:2], expected, atol=1e-5)  # exactly the smoothing baseline
    kept = solve_offsets(other, noisy, replace(fit, fallback=0.0))
    assert not kept.smoothed.any() and _err(other + kept.offsets, clean) > _err(other + offsets[:2], clean)
    assert _err(near + offsets[2:], clean) < _err(expected[:1].repeat(2, 0), clean)  # the prior's motion, kept


def test_bad_input_is_refused(clean):
    with pytest.raises(ValueError, match="same shape"):
        fit_offsets(clean, clean[:, :10])
    with pytest.raises(ValueError, match=r"\(B, F, 22, 3\)"):
        fit_offsets(clean[0], clean[0])
    with pytest.raises(ValueError, match="OffsetFit"):
        OffsetFit(lr=0.0)
    with pytest.raises(ValueError, match="OffsetFit"):
        OffsetFit(noise=-0.01)
    with pytest.raises(ValueError, match="OffsetFit"):
        OffsetFit(discrepancy=-1.0)
    with pytest.raises(ValueError, match="OffsetFit"):
        OffsetFit(fallback=-1.0)
