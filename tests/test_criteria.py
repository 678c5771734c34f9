"""Each criterion against a hand-computed value on a synthetic motion; composition; JSON round trips."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dno.optim import criteria as C
from tests import synth

F = 30


@pytest.fixture(scope="module")
def motion() -> np.ndarray:
    return synth.motion(F, seed=3).astype(np.float32)


def _loss(crit: C.Criterion, joints: np.ndarray) -> np.ndarray:
    j = torch.as_tensor(np.asarray(joints, np.float32))
    if j.dim() == 3:
        j = j[None]
    return crit.loss(j, torch.zeros(j.shape[0], j.shape[1], 263)).numpy()


def test_joint_target_mean_squared_distance(motion):
    target = motion.copy()
    target[5, 21] += [0.1, 0.0, 0.0]
    target[9, 0] += [0.0, 0.0, 0.3]
    mask = np.zeros_like(target)
    mask[5, 21] = mask[9, 0] = 1.0
    # two points with squared distances 0.01 and 0.09 → mean 0.05 m²
    np.testing.assert_allclose(_loss(C.JointTarget(target, mask, weight=2.0), motion), [0.1], rtol=1e-5)


def test_joint_target_axis_mask_and_sparse_builder(motion):
    p = motion[7, 15] + np.array([0.1, 0.2, 0.3], np.float32)
    crit = C.JointTarget.at(F, [(7, 15, tuple(p))])
    np.testing.assert_allclose(_loss(crit, motion), [0.14], rtol=1e-5)
    y_only = C.JointTarget(crit.target, crit.mask * np.array([0, 1, 0], np.float32))
    np.testing.assert_allclose(_loss(y_only, motion), [0.04], rtol=1e-5)  # one point, one axis
    with pytest.raises(ValueError, match="outside"):
        C.JointTarget.at(F, [(F, 0, (0, 0, 0))])


def test_joint_target_broadcasts_over_batch(motion):
    crit = C.JointTarget.at(F, [(0, 0, (0.0, 1.0, 0.0))])
    batch = np.stack([motion, motion + np.array([0.0, 0.5, 0.0], np.float32)])
    base = (motion[0, 0] - [0, 1, 0]) ** 2
    expected = [base.sum(), ((motion[0, 0] + [0, 0.5, 0] - [0, 1, 0]) ** 2).sum()]
    np.testing.assert_allclose(_loss(crit, batch), expected, rtol=1e-5)


def test_root_path_xz_and_xyz(motion):
    frames = np.array([0, 10, 29])
    xz = motion[frames, 0][:, [0, 2]] + np.array([0.3, 0.4], np.float32)
    np.testing.assert_allclose(_loss(C.RootPath(frames, xz), motion), [0.25], rtol=1e-5)
    xyz = motion[frames, 0] + np.array([0.0, 0.2, 0.0], np.float32)
    np.testing.assert_allclose(_loss(C.RootPath(frames, xyz, axes="xyz", weight=3.0), motion), [0.12], rtol=1e-5)
    with pytest.raises(ValueError, match="points must be"):
        C.RootPath(frames, xyz, axes="xz")


def test_keyframe_pose_global_and_relative(motion):
    frames = np.array([0, 29])
    shifted = motion[frames] + np.array([0.1, 0.1, 0.1], np.float32)
    np.testing.assert_allclose(_loss(C.KeyframePose(frames, shifted), motion), [0.03], rtol=1e-5)
    moved = motion[frames] + np.array([1.0, 0.0, -2.0], np.float32)  # same pose, elsewhere
    assert _loss(C.KeyframePose(frames, moved, relative=True), motion)[0] < 1e-10
    np.testing.assert_allclose(_loss(C.KeyframePose(frames, moved), motion), [5.0], rtol=1e-5)


def test_obstacles_penalise_depth_inside(motion):
    far = C.Obstacles(np.array([[50.0, 50.0]]), np.array([1.0]))
    assert _loss(far, motion)[0] == 0.0
    big = C.Obstacles(np.array([[0.0, 0.0]]), np.array([10.0]), joints=(0, 15), margin=0.5)
    d = np.linalg.norm(motion[:, [0, 15]][..., [0, 2]], axis=-1)
    np.testing.assert_allclose(_loss(big, motion), [((10.5 - d) ** 2).mean()], rtol=1e-5)
    with pytest.raises(ValueError, match="radius"):
        C.Obstacles(np.zeros((2, 2)), np.ones(3))


def test_foot_skating_counts_sliding_feet_in_contact(motion):
    sliding = motion.copy()
    sliding[..., 1] = -1.0  # everything far below the contact height: contact ≈ 1
    sliding[:, :, 0] = np.arange(F)[:, None] * 0.02  # every joint slides 2 cm per frame in x
    sliding[:, :, 2] = 0.0
    np.testing.assert_allclose(_loss(C.FootSkating(), sliding), [0.02**2], rtol=1e-4)
    lifted = sliding.copy()
    lifted[..., 1] = 1.0
    assert _loss(C.FootSkating(), lifted)[0] < 1e-12


def test_grounded_pulls_the_lowest_foot_down(motion):
    on_floor = motion - np.array([0.0, motion[..., [7, 8, 10, 11], 1].min(), 0.0], np.float32)
    lowest = on_floor[:, [7, 8, 10, 11], 1].min(-1)
    expected = (np.maximum(0.0, lowest - 0.02) ** 2).mean()
    np.testing.assert_allclose(_loss(C.Grounded(), on_floor), [expected], rtol=1e-5)
    floating = on_floor + np.array([0.0, 0.1, 0.0], np.float32)
    np.testing.assert_allclose(_loss(C.Grounded(weight=2.0), floating),
                               [2 * (np.maximum(0.0, lowest + 0.08) ** 2).mean()], rtol=1e-5)


def test_ground_penetration(motion):
    sunk = motion - np.array([0.0, 0.1, 0.0], np.float32)
    expected = (np.maximum(0.0, -sunk[..., 1]) ** 2).mean()
    assert expected > 0
    np.testing.assert_allclose(_loss(C.GroundPenetration(), sunk), [expected], rtol=1e-5)
    assert _loss(C.GroundPenetration(), motion + np.array([0, 0.01, 0], np.float32))[0] == 0.0


def test_content_preservation_pose_and_root_terms(motion):
    keep = C.ContentPreservation(motion, np.ones((F, 22), np.float32), pose_weight=1.0, root_weight=2.0)
    moved = motion + np.array([0.3, 0.0, 0.4], np.float32)  # the same pose on a moved path
    np.testing.assert_allclose(_loss(keep, moved), [2 * 0.25], rtol=1e-5)
    raised = motion.copy()
    raised[:, 15] += [0.0, 0.1, 0.0]  # the head 10 cm higher at every frame
    np.testing.assert_allclose(_loss(keep, raised), [0.01 / 22], rtol=1e-5)


def test_content_preservation_around_ramps_weights(motion):
    c = C.ContentPreservation.around(motion, [10], ramp=4, free_joints=(21,))
    np.testing.assert_allclose(c.weights[8:13, 0], [0.5, 0.25, 0.0, 0.25, 0.5])
    assert c.weights[0, 0] == 1.0 and np.all(c.weights[:, 21] == 0.0)
    edited = motion.copy()
    edited[10] += 0.5  # only the edited frame moves: no cost
    assert _loss(c, edited)[0] < 1e-12


def test_sum_composes_and_flattens(motion):
    a = C.GroundPenetration(floor=0.5)
    b = C.RootPath(np.array([3]), motion[[3], 0][:, [0, 2]] + 0.1)
    c = C.FootSkating(weight=10.0)
    total = a + b + c
    assert isinstance(total, C.Sum) and len(total.terms) == 3
    np.testing.assert_allclose(_loss(total, motion), _loss(a, motion) + _loss(b, motion) + _loss(c, motion),
                               rtol=1e-6)


def _all_criteria(motion) -> list[C.Criterion]:
    frames = np.array([2, 20])
    return [
        C.JointTarget.at(F, [(4, 21, (0.1, 1.2, 0.3)), (9, 0, (0.0, 0.9, 0.5))], weight=0.5),
        C.RootPath(frames, motion[frames, 0][:, [0, 2]]),
        C.KeyframePose(frames, motion[frames] + 0.05, relative=True),
        C.Obstacles(np.array([[0.1, 0.5], [0.0, 1.0]]), np.array([0.3, 0.2]), joints=(0, 20, 21)),
        C.FootSkating(height=0.04), C.GroundPenetration(floor=0.01), C.Grounded(height=0.03),
        C.ContentPreservation.around(motion, [12], ramp=5),
    ]


def test_json_round_trip_every_criterion(motion):
    items = _all_criteria(motion)
    for crit in [*items, C.Sum(tuple(items))]:
        text = crit.to_json()
        back = C.Criterion.from_json(text)
        assert type(back) is type(crit)
        assert back.to_json() == text
        np.testing.assert_allclose(_loss(back, motion + 0.02), _loss(crit, motion + 0.02), rtol=1e-6)


def test_json_refuses_unknown_type():
    with pytest.raises(ValueError, match="unknown criterion type"):
        C.Criterion.from_json('{"type": "Teleport"}')


def test_losses_are_differentiable(motion):
    j = torch.as_tensor(motion[None]).requires_grad_(True)
    total = C.Sum(tuple(_all_criteria(motion)))
    total.loss(j, torch.zeros(1, F, 263)).sum().backward()
    assert torch.isfinite(j.grad).all() and j.grad.abs().sum() > 0


def test_bad_joint_shape_is_refused():
    with pytest.raises(ValueError, match="joints must be"):
        C.GroundPenetration().loss(torch.zeros(5, 22, 3), torch.zeros(5, 263))


def test_content_preservation_can_hold_the_root_everywhere(motion):
    c = C.ContentPreservation.around(motion, [10], ramp=4, hold_root=True)
    assert np.all(c.weights[:, 0] == 1.0) and c.weights[10, 5] == 0.0


def test_jerk_is_zero_for_constant_acceleration_and_exact_for_a_cubic():
    from dno.optim.criteria import Jerk

    t = torch.arange(10, dtype=torch.float64)
    quad = (0.01 * t**2)[None, :, None, None].expand(1, 10, 22, 3)
    assert float(Jerk().loss(quad, None)) == pytest.approx(0.0, abs=1e-18)
    cubic = (0.001 * t**3)[None, :, None, None].expand(1, 10, 22, 3)  # third difference 0.006 m per frame³
    expected = 3 * (0.006 * 20**3) ** 2  # three axes, (m/s³)²
    assert float(Jerk(weight=2.0).loss(cubic, None)) == pytest.approx(2 * expected, rel=1e-9)
