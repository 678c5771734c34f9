"""A tiny randomly initialised prior for DNO tests: no trained weights needed, fast on CPU."""

from __future__ import annotations

from dataclasses import replace

import torch

from dno.motion.representation import joints_to_features
from dno.prior.model import Denoiser
from dno.prior.prior import Prior, feature_stats
from dno.prior.train import TINY as TINY_TRAIN
from tests import synth

TINY = replace(TINY_TRAIN, max_frames=64)  # dno.prior.train's smoke-test size


def tiny_prior(seed: int = 0) -> Prior:
    """A Denoiser(TINY) with seeded random weights and feature statistics of synthetic motions."""
    torch.manual_seed(seed)
    model = Denoiser(TINY).eval().requires_grad_(False)
    feats = [joints_to_features(synth.motion(60, s), synth.offsets()) for s in range(3)]
    mean, std = feature_stats(feats)
    return Prior(model, torch.as_tensor(mean), torch.as_tensor(std), synth.offsets(), [], [], ddim_steps=2)
