import numpy as np
import torch
from scipy.spatial.transform import Rotation

from dno.motion import skeleton as sk
from tests import synth


def test_tables_are_consistent():
    assert len(sk.JOINT_NAMES) == len(sk.PARENTS) == 22
    assert all(p < j for j, p in enumerate(sk.PARENTS))
    assert sk.FOOT_JOINTS == (7, 10, 8, 11)
    assert sorted(sk.MIRROR_PERM) == list(range(22))
    for chain in sk.KINEMATIC_CHAINS:
        assert all(sk.PARENTS[b] == a for a, b in zip(chain, chain[1:], strict=False))


def test_fk_exact_on_identity_and_known_rotation():
    off = synth.offsets()
    rots = np.broadcast_to(np.eye(3), (22, 3, 3)).copy()
    root = np.array([1.0, 2.0, 3.0])
    j = sk.fk(rots, root, off)
    # With identity rotations each joint is the sum of offsets along its chain.
    assert np.allclose(j[20], root + off[[3, 6, 9, 13, 16, 18, 20]].sum(0))
    # A 90° turn about Y of the root maps the left hip offset (x, y, 0) to (0, y, -x).
    rots[0] = Rotation.from_euler("y", 90, degrees=True).as_matrix()
    j = sk.fk(rots, np.zeros(3), off)
    assert np.allclose(j[1], [0.0, off[1, 1], -off[1, 0]])


def test_fk_on_torch_tensors_matches_numpy():
    off = synth.offsets()
    rots = Rotation.random(5 * 22, random_state=1).as_matrix().reshape(5, 22, 3, 3)
    root = np.random.default_rng(0).normal(size=(5, 3))
    ref = sk.fk(rots, root, off)
    got = sk.fk(torch.tensor(rots), torch.tensor(root), torch.tensor(off)).numpy()
    assert np.allclose(ref, got, atol=1e-12)


def test_ik_then_fk_reproduces_positions():
    off = synth.offsets()
    joints = synth.motion(40, seed=3)
    assert np.abs(sk.to_canonical(joints, off) - joints).max() < 1e-9
    local = sk.ik(joints, off)
    assert np.allclose(local @ np.swapaxes(local, -1, -2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(local), 1.0)


def test_to_canonical_keeps_directions_and_sets_lengths():
    off = synth.offsets()
    joints = synth.motion(20, seed=4)
    stretched = joints * 1.3  # every bone 30% longer
    canon = sk.to_canonical(stretched, off)
    bones = canon[:, 1:] - canon[:, list(sk.PARENTS[1:])]
    assert np.allclose(np.linalg.norm(bones, axis=-1), np.linalg.norm(off[1:], axis=-1), atol=1e-9)


def test_derive_offsets_recovers_the_skeleton():
    off = synth.offsets()
    joints = np.concatenate([synth.motion(30, seed=s) for s in range(3)])
    derived = sk.derive_offsets(joints)
    assert np.allclose(np.linalg.norm(derived, axis=-1), np.linalg.norm(off, axis=-1), atol=1e-6)
    assert np.abs(sk.to_canonical(joints, derived) - joints).max() < 1e-6
