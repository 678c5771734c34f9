"""Foot locking (dno.motion.footlock): contact runs, planted toes, unchanged bones and heights, the reach limit."""

import numpy as np
from scipy.spatial.transform import Rotation

from dno.evaluation.metrics import bone_lengths
from dno.motion.footlock import LEGS, REACH, contact_runs, lock_feet
from dno.motion.skeleton import fk
from tests import synth


def test_contact_runs_are_half_open_and_skip_short_ones():
    flags = np.array([0, 1, 1, 1, 0, 1, 0, 0, 1, 1], dtype=bool)
    assert contact_runs(flags) == [(1, 4), (8, 10)]
    assert contact_runs(flags, min_run=1) == [(1, 4), (5, 6), (8, 10)]
    assert contact_runs(np.zeros(5, dtype=bool)) == []


def _gliding(speed: float) -> tuple[np.ndarray, np.ndarray]:
    """A rigid pose with bent knees carried forward at `speed` m/s: both feet glide; the left toe
    is flagged in contact over frames 20-31."""
    rots = np.broadcast_to(np.eye(3), (60, 22, 3, 3)).copy()
    rots[:, [1, 2]] = Rotation.from_rotvec([-0.5, 0.0, 0.0]).as_matrix()  # hips flexed
    rots[:, [4, 5]] = Rotation.from_rotvec([1.0, 0.0, 0.0]).as_matrix()  # knees bent
    root = np.stack([np.zeros(60), np.ones(60), speed * np.arange(60) / 20.0], axis=-1)
    joints = fk(rots, root, synth.offsets())
    joints[..., 1] -= joints[:, 10, 1].min() - 0.02
    contacts = np.zeros((60, 4), dtype=bool)
    contacts[20:32, 1] = True  # the left toe (column 1 of FOOT_JOINTS = 7, 10, 8, 11)
    return joints, contacts


def _speed(points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(points[:, [0, 2]], axis=0), axis=-1) * 20


def test_a_gliding_toe_in_contact_stands_still_and_nothing_else_changes():
    joints, contacts = _gliding(0.3)
    locked = lock_feet(joints, contacts, sigma=0.0)
    assert _speed(joints[20:32, 10]).mean() > 0.2
    assert _speed(locked[20:32, 10]).max() < 1e-6  # held on the run's anchor
    assert np.allclose(locked[:, [7, 10], 1], joints[:, [7, 10], 1])  # the foot keeps its height: never lifted
    assert np.allclose(bone_lengths(locked), bone_lengths(joints), atol=1e-6)
    still = [j for j in range(22) if j not in LEGS[0][1:]]  # all but the left knee, ankle and toe
    assert np.array_equal(locked[:, still], joints[:, still])
    assert np.array_equal(locked[:5], joints[:5]) and np.array_equal(locked[-5:], joints[-5:])  # away from the run


def test_smoothing_keeps_bones_and_reach_and_still_slows_the_toe():
    joints, contacts = _gliding(0.3)
    locked = lock_feet(joints[None], contacts[None])[0]
    assert np.allclose(bone_lengths(locked), bone_lengths(joints), atol=1e-6)
    assert _speed(locked[22:30, 10]).mean() < 0.25 * _speed(joints[22:30, 10]).mean()


def test_an_unreachable_anchor_stops_at_the_reach_limit():
    joints, contacts = _gliding(4.0)  # 4 m/s: the anchor is metres away by the run's end
    contacts[:, 1] = True
    locked = lock_feet(joints, contacts, sigma=0.0)
    hip, knee, ankle = 1, 4, 7
    full = np.linalg.norm(joints[:, knee] - joints[:, hip], axis=-1) + np.linalg.norm(
        joints[:, ankle] - joints[:, knee], axis=-1)
    before = np.linalg.norm(joints[:, ankle] - joints[:, hip], axis=-1)
    after = np.linalg.norm(locked[:, ankle] - locked[:, hip], axis=-1)
    assert np.all(after <= np.maximum(REACH * full, before) + 1e-6)
    assert np.isfinite(locked).all() and np.allclose(bone_lengths(locked), bone_lengths(joints), atol=1e-6)


def test_what_a_leg_cannot_reach_moves_the_whole_body_a_little_over_the_floor():
    joints, contacts = _gliding(1.5)  # ±0.45 m from the anchor over the run: beyond the bent leg's reach
    legs_only = lock_feet(joints, contacts, body_shift=0.0)
    with_body = lock_feet(joints, contacts, body_shift=0.2)
    move = with_body[:, 0] - joints[:, 0]  # the pelvis
    assert np.abs(move).max() > 0.01 and np.linalg.norm(move, axis=-1).max() <= 0.2 + 1e-9
    assert np.allclose(move[:, 1], 0.0)  # over the floor only
    assert np.allclose(with_body[:, 15] - joints[:, 15], move)  # the head moves with it: the whole body
    run = slice(20, 32)
    assert _speed(with_body[run, 10]).mean() < _speed(legs_only[run, 10]).mean()  # the toe holds better
    assert np.allclose(bone_lengths(with_body), bone_lengths(joints), atol=1e-6)
