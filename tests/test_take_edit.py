"""Edits applied onto the take's own rig (dno.motion.take_edit)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dno.motion.bvh import channel_starts
from dno.motion.skeleton import JOINT_NAMES
from dno.motion.take import TakeError, read_take, take_joints, take_view, write_take
from dno.motion.take_edit import apply_edit, native_delta
from tests.rigs import rig, write_rig

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
ARM = [JOINT_NAMES.index(n) for n in ("right_shoulder", "right_elbow", "right_wrist")]
SPINE = [JOINT_NAMES.index(n) for n in ("spine1", "spine2", "spine3")]
EXACT = [t for t in range(len(JOINT_NAMES)) if t not in SPINE]


def _bump(frames: int, start: int, stop: int) -> np.ndarray:
    """(frames,) zero outside [start, stop), a smooth hump inside."""
    out = np.zeros(frames)
    k = np.arange(start, stop)
    out[k] = np.sin(np.pi * (k - start + 1) / (stop - start + 1))
    return out


def _arm_and_body_edit(joints: np.ndarray, bump: np.ndarray) -> np.ndarray:
    """Rotate the right arm about the shoulder, turn the whole body about the pelvis and move it."""
    out = joints.astype(np.float64).copy()
    swing = Rotation.from_rotvec(np.outer(bump, [0.0, 0.3, 0.9])).as_matrix()
    sh = out[:, ARM[0]]
    for k in ARM[1:]:
        out[:, k] = sh + np.einsum("fij,fj->fi", swing, out[:, k] - sh)
    turn = Rotation.from_rotvec(np.outer(bump, [0.0, 0.5, 0.0])).as_matrix()
    pelvis = out[:, :1]
    out = pelvis + np.einsum("fij,fkj->fki", turn, out - pelvis)
    return out + bump[:, None, None] * np.array([0.15, 0.02, -0.1])


@pytest.mark.parametrize(("style", "orders"), [("mixamo", "ZXY"), ("vicon", "XYZ"), ("iclone", "ZYX"),
                                               ("blender", "YZX")])
def test_an_edit_lands_on_the_rig_and_leaves_everything_else_alone(tmp_path, style: str, orders: str) -> None:
    names = rig(style)[0]
    write_rig(tmp_path / "src.bvh", style, frames=121, fps=60, orders=[orders] * len(names), seed=3)
    take = read_take(tmp_path / "src.bvh")
    view = take_view(take)
    before = take_joints(take, view=view)  # 20 fps
    bump = _bump(len(before), 10, 30)
    after = _arm_and_body_edit(before, bump)
    edited = apply_edit(take, before, after, view=view)
    write_take(tmp_path / "out.bvh", edited)
    back = read_take(tmp_path / "out.bvh")
    assert back.names == take.names and back.channels == take.channels and back.frame_time == take.frame_time
    np.testing.assert_allclose(take_joints(back, view=view)[:, EXACT], after[:, EXACT], atol=2e-4)
    touched = np.flatnonzero(np.abs(native_delta(after - before, take)).max(axis=(1, 2)) > 0)
    untouched = np.setdiff1d(np.arange(take.num_frames), touched)
    assert 50 < len(touched) < 70
    np.testing.assert_array_equal(back.rows(untouched), take.rows(untouched))
    starts = channel_starts(take.channels)
    fingers = [starts[j] + k for j, n in enumerate(take.names) if "Index" in n or "ForeArmTwist" in n
               for k in range(len(take.channels[j]))]
    np.testing.assert_allclose(back.rows()[:, fingers], take.rows()[:, fingers], atol=0.5e-6)  # own local rotations
    step = np.abs(back.rows(touched) - take.rows(touched))
    assert step.max() < 120  # angles stay on the capture's branch (no 360° jumps)


def test_a_zero_edit_changes_nothing_bit_for_bit(tmp_path) -> None:
    write_rig(tmp_path / "src.bvh", "smpl", frames=40, fps=30)
    take = read_take(tmp_path / "src.bvh")
    joints = take_joints(take)
    same = apply_edit(take, joints, joints.copy())
    np.testing.assert_array_equal(same.values, take.values)
    write_take(tmp_path / "a.bvh", take)
    write_take(tmp_path / "b.bvh", same)
    assert (tmp_path / "a.bvh").read_bytes() == (tmp_path / "b.bvh").read_bytes()
    assert (tmp_path / "a.bvh").read_text().split("MOTION")[1] == (tmp_path / "src.bvh").read_text().split("MOTION")[1]


def test_an_edit_on_a_z_up_rig_comes_back_in_its_own_axes(tmp_path) -> None:
    write_rig(tmp_path / "z.bvh", "blender", frames=61, fps=30, z_up=True)
    take = read_take(tmp_path / "z.bvh")
    before = take_joints(take)
    after = _arm_and_body_edit(before, _bump(len(before), 5, 25))
    back = apply_edit(take, before, after)
    got = take_joints(back)
    np.testing.assert_allclose(got[::2, EXACT], after[::2, EXACT], atol=2e-4)  # 20 fps frames that are native


def test_bad_edits_are_refused(tmp_path) -> None:
    write_rig(tmp_path / "src.bvh", "vicon", frames=10)
    take = read_take(tmp_path / "src.bvh")
    joints = take_joints(take)
    with pytest.raises(TakeError, match=r"original and edited joints \(F, 22, 3\)"):
        apply_edit(take, joints, joints[:, :21])


def test_a_real_take_takes_the_edit_on_its_own_rig(tmp_path) -> None:
    files = sorted((MOCAP / "bandai").glob("dataset-2_walk_normal_00*.bvh.gz"))
    if not files:
        pytest.skip(f"{MOCAP / 'bandai'} not found")
    take = read_take(files[0])
    view = take_view(take)
    before = take_joints(take, view=view)
    after = _arm_and_body_edit(before, _bump(len(before), 40, 80))
    write_take(tmp_path / "out.bvh", apply_edit(take, before, after, view=view))
    got = take_joints(read_take(tmp_path / "out.bvh"), view=view)
    assert np.linalg.norm(got[:, ARM[2]] - after[:, ARM[2]], axis=-1).max() < 0.02  # 2 cm at the wrist


def test_a_wrist_moved_alone_is_reached_at_the_rigs_bone_lengths(tmp_path) -> None:
    write_rig(tmp_path / "src.bvh", "mixamo", frames=61, fps=20, seed=5)
    take = read_take(tmp_path / "src.bvh")
    before = take_joints(take)
    after = before.astype(np.float64).copy()
    bump = _bump(len(before), 10, 30)
    toward = 0.35 * (before[:, ARM[0]] - before[:, ARM[2]]) + np.array([0.0, 0.03, 0.0])  # within reach
    after[:, ARM[2]] += bump[:, None] * toward  # the forearm alone cannot follow: the elbow must bend
    got = take_joints(apply_edit(take, before, after))
    reach = np.linalg.norm(got[:, ARM[2]] - after[:, ARM[2]], axis=-1)
    assert reach.max() < 1e-4
    elbow_moved = np.linalg.norm(got[:, ARM[1]] - before[:, ARM[1]], axis=-1)
    assert elbow_moved[20] > 0.01 and elbow_moved[:10].max() == 0.0
    bones = [np.linalg.norm(j[:, ARM[2]] - j[:, ARM[1]], axis=-1) for j in (got, before)]
    np.testing.assert_allclose(bones[0], bones[1], atol=1e-5)  # the rig's forearm, not the edit's
