import math

import torch

from dno.evaluation.metrics import TOES
from dno.motion.skeleton import FPS
from dno.prior.train import STANCE_SOFTMIN, stance

FRAMES = 40


def velocities(root: float, left: float, right: float) -> torch.Tensor:
    """Joint velocities (1, FRAMES-1, 22, 3) in metres per frame: every joint at the root's speed (m/s) along
    x, the two toes at their own."""
    vel = torch.zeros(1, FRAMES - 1, 22, 3)
    vel[..., 0] = root / FPS
    vel[..., TOES[0], 0], vel[..., TOES[1], 0] = left / FPS, right / FPS
    return vel


def test_a_glide_costs_the_slower_toe_speed_and_a_planted_walk_nothing():
    glide = float(stance(velocities(1.5, 1.5, 1.5)))
    assert math.isclose(glide, (1.5 - STANCE_SOFTMIN * math.log(2)) / 0.1, rel_tol=1e-4)
    assert abs(float(stance(velocities(1.5, 0.0, 3.0)))) < 2e-3  # the left toe stands
    assert float(stance(velocities(1.5, 0.8, 3.0))) > 7.5  # the slower toe sets the cost
    assert float(stance(velocities(0.3, 1.5, 1.5))) == 0.0  # standing still: nothing travels


def test_the_ramp_of_the_root_speed_and_the_sample_weights():
    half = float(stance(velocities(0.75, 1.0, 1.0)))  # halfway up the ramp: the ratio is still the toe speed
    assert math.isclose(half, (1.0 - STANCE_SOFTMIN * math.log(2)) / 0.1, rel_tol=1e-4)
    both = torch.cat([velocities(1.5, 1.0, 1.0), velocities(1.5, 1.0, 1.0)])
    assert math.isclose(float(stance(both, torch.tensor([1.0, 0.0]))), 0.5 * float(stance(both)), rel_tol=1e-5)


def test_only_the_toes_are_pushed_not_the_root():
    vel = velocities(1.5, 1.2, 1.4).requires_grad_()
    stance(vel).backward()
    assert vel.grad[..., 0, :].abs().max() == 0  # the root's speed only gates (detached)
    assert vel.grad[..., TOES[0], 0].min() > 0  # the slower toe is slowed most
    assert vel.grad[..., TOES[0], 0].sum() > vel.grad[..., TOES[1], 0].sum()
