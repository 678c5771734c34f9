"""Smooth offsets that bring an observed motion's low frequencies back onto the prior's motion.

DNO through a short chain lands some 5-8 cm from a take (the prior cannot make every motion), and what
it misses is mostly slow: where the body stands, how far a hand reaches. Refinement of a noisy take
therefore adds, on top of the prior's motion, per-joint offsets that follow the observed joints but
change slowly (their second difference is penalised, so the input's frame-to-frame noise does not come
back), keep the prior's bone lengths, and do not slide a foot that is on the floor. The prior gives the
motion's detail (contacts, the shape of each frame); the offsets give it the take's place. They are as slow as
the take is noisy, and follow it closer where the prior's motion stays farther from it than its noise. A
motion the prior cannot make at all (DNO lands far from it, in detail the slow offsets cannot carry: another
studio's dance) stays much farther from the input than the smoothing baseline; its result is then that
baseline, the observed joints smoothed, rather than a prior's motion that is worse than its own input.
Measurements: assets/MODEL_CARD.md, "Refinement: the prior's motion plus smooth offsets".

Joints are (B, F, 22, 3) metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d

from dno.motion.skeleton import FOOT_JOINTS, NUM_JOINTS, PARENTS


@dataclass(frozen=True)
class OffsetFit:
    """Settings of `fit_offsets` (the loss terms are means over frames and joints, in m²)."""

    sigma: float = 3.0  # frames: the start is the Gaussian-smoothed difference observed - motion
    smooth: float = 100.0  # weight of the offsets' squared second difference (per frame²) at NOISE_REF noise ...
    noise: float | None = None  # m: ... scaled by (noise / NOISE_REF)²; None: each motion's own, `noise_level`
    # refit slower-weighted where the result stays farther than this x the noise (0: never). 1.25, not 1.1: the noise
    # measured per joint and axis still reads a capture's rotation noise about 8 % low, and at 1.1 the refits chased
    # it (jitter 2.4x the clean take's on Bandai's longest validation take; 1.25: 1.15x)
    discrepancy: float = 1.25
    # after the refits, a result farther from the observed joints than this x the smoothing baseline is (Gaussian,
    # FALLBACK_SIGMA frames; at least FALLBACK_FLOOR) is a motion the prior cannot make: it is that baseline instead.
    # 0: never. (Measured: 1.08-1.28x where the prior makes the motion, 1.62-2.1x where it cannot.)
    fallback: float = 1.45
    feet: float = 100.0  # weight of the squared horizontal step of a foot joint near the floor
    bones: float = 10.0  # weight of the squared change of each bone's length from the motion's own
    contact_height: float = 0.05  # m: a foot joint lower than this counts as on the floor (soft)
    softness: float = 0.01  # m: width of that soft threshold
    steps: int = 300
    lr: float = 3e-3

    def __post_init__(self):
        if self.sigma < 0 or min(self.smooth, self.feet, self.bones) < 0 or self.steps < 0 or self.lr <= 0 \
                or (self.noise is not None and self.noise < 0) or self.discrepancy < 0 or self.fallback < 0:
            raise ValueError("OffsetFit needs sigma, smooth, feet, bones, steps, noise, discrepancy, fallback >= 0 and "
                             f"lr > 0, got {self}")


DEFAULT = OffsetFit()
NOISE_REF = 0.05  # m per coordinate: the noise `OffsetFit.smooth` is set for
MIN_NOISE = 0.005  # m: the least noise a motion is taken to have (a clean take still gets slow offsets)
DISCREPANCY_ROUNDS = 5  # at most this many refits, each with a quarter of the smoothness weight
FALLBACK_SIGMA = 2.0  # frames (0.1 s at 20 fps): the smoothing baseline a motion the prior cannot make gets
# m: the baseline's distance from the input `fallback` counts as at least. On a clean take the baseline is mm away,
# while the prior's motion plus its offsets stays 1-3 cm off (its own miss, and the feet it plants): no failure
FALLBACK_FLOOR = 0.02


class Offsets(NamedTuple):
    """What `solve_offsets` gives: offsets (B, F, 22, 3) to add to the motion, and smoothed (B,) bool: the
    motions the prior could not make, whose result (motion + offsets) is the observed joints smoothed."""

    offsets: np.ndarray
    smoothed: np.ndarray


def noise_level(joints: np.ndarray) -> np.ndarray:
    """(B,) the RMS std (m) of white noise on joints (B, F, 22, 3) per coordinate, from the median absolute second
    difference of each joint and axis over the frames (a captured motion's own is a few mm; white noise of std s
    gives s·√6). Per joint and axis, because a capture's noise sits in its solved rotations: larger on the joints
    far down a limb and across the bone than along it, so one median over them all reads it low (2.0 cm against
    3.75 on a take with rotation noise, whose refits then put the noise back)."""
    d2 = joints[:, 2:] - 2 * joints[:, 1:-1] + joints[:, :-2]
    per = np.median(np.abs(d2), axis=1) / (0.6745 * np.sqrt(6.0))  # (B, 22, 3)
    return np.sqrt(np.mean(per**2, axis=(1, 2)))


def _rms(d: np.ndarray) -> np.ndarray:
    """(B,) the RMS per coordinate of differences d (B, F, 22, 3)."""
    return np.sqrt(np.mean(d**2, axis=(1, 2, 3)))


def _check(a: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(a, np.float32)
    if a.ndim != 4 or a.shape[2:] != (NUM_JOINTS, 3):
        raise ValueError(f"{name} must be (B, F, {NUM_JOINTS}, 3) metres, got {a.shape}")
    return a


def _bone_lengths(j: torch.Tensor) -> torch.Tensor:
    return (j[:, :, 1:] - j[:, :, list(PARENTS[1:])]).norm(dim=-1)  # (B, F, 21)


def _foot_slide(j: torch.Tensor, fit: OffsetFit) -> torch.Tensor:
    """(B,) mean squared horizontal step of the foot joints, weighted by how near the floor they are. The
    weight is held fixed (detached): the offsets should plant a sliding foot, not lift it off the floor."""
    p = j[:, :, list(FOOT_JOINTS)]  # (B, F, 4, 3)
    step = (p[:, 1:] - p[:, :-1])[..., [0, 2]].square().sum(-1)
    top = torch.maximum(p[:, 1:, :, 1], p[:, :-1, :, 1]).detach()
    return (torch.sigmoid((fit.contact_height - top) / fit.softness) * step).flatten(1).mean(-1)


def _fit(base: torch.Tensor, target: torch.Tensor, start: np.ndarray, smooth: torch.Tensor,
         fit: OffsetFit) -> np.ndarray:
    """Adam on the offsets of `fit_offsets` from `start`, with a smoothness weight per motion (B,)."""
    r = torch.tensor(start, requires_grad=True)
    lengths = _bone_lengths(base)
    opt = torch.optim.Adam([r], lr=fit.lr)
    with torch.enable_grad():
        for _ in range(fit.steps):
            j = base + r
            acc = r[:, 2:] - 2 * r[:, 1:-1] + r[:, :-2]
            loss = ((j - target).square().sum(-1).flatten(1).mean(-1)
                    + smooth * acc.square().sum(-1).flatten(1).mean(-1)
                    + fit.feet * _foot_slide(j, fit)
                    + fit.bones * (_bone_lengths(j) - lengths).square().flatten(1).mean(-1))
            opt.zero_grad()
            loss.sum().backward()
            opt.step()
    return r.detach().numpy()


def fit_offsets(motion: np.ndarray, observed: np.ndarray, fit: OffsetFit = DEFAULT) -> np.ndarray:
    """Offsets (B, F, 22, 3) to add to motion (B, F, 22, 3) so that it follows observed (same shape) slowly
    (`solve_offsets`' offsets)."""
    return solve_offsets(motion, observed, fit).offsets


def solve_offsets(motion: np.ndarray, observed: np.ndarray, fit: OffsetFit = DEFAULT) -> Offsets:
    """Offsets (B, F, 22, 3) to add to motion (B, F, 22, 3) so that it follows observed (same shape) slowly.

    Minimises |motion + r - observed|² + smooth (noise / NOISE_REF)² |Δ²r|² + feet · slide(motion + r) +
    bones · |Δ bone|² by Adam from r = G_sigma(observed - motion): the noisier the observed joints, the slower
    the offsets. Where the result is still farther from observed than `discrepancy` x the noise (RMS per
    coordinate: the motion is not the observed one, e.g. one the prior cannot make), the smoothness weight is
    quartered and the fit run again, up to DISCREPANCY_ROUNDS times and never below a clean take's weight
    (Morozov's discrepancy principle). A motion still farther from observed than `fallback` x the smoothing
    baseline (Gaussian, FALLBACK_SIGMA frames; at least FALLBACK_FLOOR) is one the prior cannot make: its
    offsets make it that baseline, and `smoothed` says so. With fit.steps = 0 the result is the start."""
    motion, observed = _check(motion, "motion"), _check(observed, "observed")
    if motion.shape != observed.shape:
        raise ValueError(f"motion {motion.shape} and observed {observed.shape} must have the same shape")
    start = gaussian_filter1d(observed - motion, fit.sigma, axis=1, mode="nearest") if fit.sigma > 0 \
        else observed - motion
    if fit.steps == 0 or motion.shape[1] < 3:
        return Offsets(start.astype(np.float32), np.zeros(len(motion), bool))
    base, target = torch.tensor(motion), torch.tensor(observed)
    noise = np.maximum(noise_level(observed) if fit.noise is None else np.full(len(observed), fit.noise), MIN_NOISE)
    var = noise**2  # each motion's smoothness weight, in fit.smooth / NOISE_REF² (quartered by each refit)
    out = np.empty_like(start)
    todo = np.arange(len(observed))
    for _ in range(DISCREPANCY_ROUNDS + 1):
        smooth = fit.smooth * np.maximum(var[todo], MIN_NOISE**2) / NOISE_REF**2  # never below a clean take's
        out[todo] = _fit(base[todo], target[todo], start[todo], torch.tensor(smooth, dtype=torch.float32), fit)
        rms = _rms(motion[todo] + out[todo] - observed[todo])
        far = (rms > fit.discrepancy * noise[todo]) & (var[todo] > MIN_NOISE**2)
        todo = todo[far] if fit.discrepancy > 0 else todo[:0]
        if not len(todo):
            break
        var[todo] /= 4.0
    if not np.all(np.isfinite(out)):
        raise ValueError("the offset fit gave a non-finite motion; check the observed joints for NaN")
    smoothed = np.zeros(len(motion), bool)
    if fit.fallback > 0:
        baseline = gaussian_filter1d(observed, FALLBACK_SIGMA, axis=1, mode="nearest")
        smoothed = _rms(motion + out - observed) > fit.fallback * np.maximum(_rms(baseline - observed), FALLBACK_FLOOR)
        out[smoothed] = baseline[smoothed] - motion[smoothed]
    return Offsets(out.astype(np.float32), smoothed)
