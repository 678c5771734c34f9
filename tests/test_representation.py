import numpy as np
import torch

from dno.motion.placement import HEADING_SIGMA, canonicalize
from dno.motion.representation import (
    FEATURE_DIM,
    SLICES,
    features_to_joints,
    features_to_joints_np,
    joints_to_features,
    mirror_joints,
)
from tests import synth


def test_round_trip_within_1mm():
    off = synth.offsets()
    for seed in range(3):
        joints = synth.motion(80, seed=seed, speed=1.2)
        feats = joints_to_features(joints, off)
        assert feats.shape == (80, FEATURE_DIM)
        back = features_to_joints_np(feats)
        assert np.abs(back - canonicalize(joints, floor=False, sigma=HEADING_SIGMA)).max() < 1e-3


def test_features_are_invariant_to_placement():
    off = synth.offsets()
    joints = synth.motion(50, seed=1)
    c, s = np.cos(0.7), np.sin(0.7)
    turn = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    moved = joints @ turn.T + np.array([3.0, 0.0, -2.0])
    a, b = joints_to_features(joints, off), joints_to_features(moved, off)
    assert np.abs(a - b).max() < 1e-4


def test_known_values_of_a_straight_walk():
    off = synth.offsets()
    joints = synth.motion(40, seed=0)
    joints[..., 0] -= joints[:, :1, 0]  # no sideways sway of the root
    feats = joints_to_features(joints, off)
    assert np.allclose(feats[:, SLICES["root_y"]][:, 0], joints[:, 0, 1], atol=1e-6)
    contact = feats[:, SLICES["contact"]]
    assert set(np.unique(contact)) <= {0.0, 1.0}


def test_features_to_joints_is_differentiable():
    off = synth.offsets()
    feats = torch.tensor(joints_to_features(synth.motion(30), off), requires_grad=True)
    features_to_joints(feats)[..., 20, :].sum().backward()
    assert feats.grad is not None and torch.isfinite(feats.grad).all()
    assert feats.grad[:, SLICES["rot"]].abs().max() == 0  # recovery uses positions only


def test_mirror_is_an_involution_and_swaps_sides():
    joints = synth.motion(10)
    m = mirror_joints(joints)
    assert np.allclose(mirror_joints(m), joints)
    assert np.allclose(m[:, 1, 0], -joints[:, 2, 0])
