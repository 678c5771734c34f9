"""Takes (dno.motion.take): reading any rig, the prior's view through the joint map, writing back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dno.motion.bvh import BvhError, read_bvh
from dno.motion.bvh_write import write_channels
from dno.motion.joint_map import JointMapError, guess_joint_map
from dno.motion.skeleton import JOINT_NAMES
from dno.motion.take import TakeError, read_take, take_joints, take_view, write_take
from tests.rigs import STYLES, rig, write_rig

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]
SPINE = [JOINT_NAMES.index(n) for n in ("spine1", "spine2", "spine3")]
EXACT = [t for t in range(len(JOINT_NAMES)) if t not in SPINE]  # joints a rig has one to one


def _mocap(folder: str, pattern: str) -> Path:
    files = sorted((MOCAP / folder).glob(pattern))
    if not files:
        pytest.skip(f"{MOCAP / folder} not found (the shared mocap folder beside the repo)")
    return files[0]


@pytest.mark.parametrize("style", sorted(STYLES))
def test_every_naming_maps_and_gives_the_true_joint_positions(tmp_path, style: str) -> None:
    truth = write_rig(tmp_path / f"{style}.bvh", style)
    take = read_take(tmp_path / f"{style}.bvh")
    assert take.unit == "cm" and take.num_joints == len(rig(style)[0])
    joints = take_joints(take, fps=60)
    assert joints.shape == truth.shape and joints.dtype == np.float32
    np.testing.assert_allclose(joints[:, EXACT], truth[:, EXACT], atol=2e-5)
    # the spine joints lie on the pelvis → neck path, between the rig's own spine joints
    assert np.all(joints[:, SPINE, 1] > joints[:, [0], 1]) and np.all(joints[:, SPINE, 1] < joints[:, [12], 1])


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(style=st.sampled_from(sorted(STYLES)), orders=st.lists(st.sampled_from(ORDERS), min_size=40, max_size=40),
       unit=st.sampled_from([1.0, 100.0, 1 / 0.0254]), z_up=st.booleans(), seed=st.integers(0, 2**16),
       gz=st.booleans())
def test_round_trip_over_orders_units_and_up_axes(tmp_path, style, orders, unit, z_up, seed, gz) -> None:
    path = tmp_path / f"rt.bvh{'.gz' if gz else ''}"
    truth = write_rig(path, style, frames=12, orders=orders, unit_per_m=unit, seed=seed, z_up=z_up)
    take = read_take(path)
    assert take.metres_per_unit == pytest.approx(1 / unit)
    np.testing.assert_allclose(take_joints(take, fps=60)[:, EXACT], truth[:, EXACT], atol=5e-5)
    write_take(tmp_path / "again.bvh", take)
    again = read_take(tmp_path / "again.bvh")
    assert again.names == take.names and again.channels == take.channels and again.frame_time == take.frame_time
    np.testing.assert_array_equal(again.rows(), take.rows())  # to the file's precision: identical values
    np.testing.assert_array_equal(again.offsets, take.offsets)


def test_a_unit_can_be_given_and_an_implausible_size_asks_for_one(tmp_path) -> None:
    write_rig(tmp_path / "mm.bvh", "mixamo", unit_per_m=1000.0)
    assert read_take(tmp_path / "mm.bvh").unit == "mm"
    assert read_take(tmp_path / "mm.bvh", unit="cm").metres_per_unit == 0.01
    write_rig(tmp_path / "huge.bvh", "mixamo", unit_per_m=1e6)
    with pytest.raises(TakeError, match=r"huge.bvh: the rest pose spans .* pass unit="):
        read_take(tmp_path / "huge.bvh")


def test_unknown_names_raise_a_joint_map_error_that_says_how_to_map(tmp_path) -> None:
    names, parents, offsets, _ = rig("vicon")
    odd = [f"bone{j:02d}" for j in range(len(names))]
    write_channels(tmp_path / "odd.bvh", odd, parents, offsets, [("Xposition", "Yposition", "Zposition")] +
                   [()] * (len(odd) - 1), {}, np.zeros((2, 3)), 1 / 30)
    take = read_take(tmp_path / "odd.bvh", unit="m")
    with pytest.raises(JointMapError) as info:
        take_joints(take)
    text = str(info.value)
    assert "odd.bvh" in text and "pelvis, left_hip" in text and "bone00, bone01" in text
    assert "joint_map=" in text and "JSON" in text
    mapping = {JOINT_NAMES[t]: odd[j] for j, t in enumerate(rig("vicon")[3]) if t >= 0}
    mapping["spine3"] = [[mapping["spine2"], 0.5], [mapping["neck"], 0.5]]
    (tmp_path / "map.json").write_text(json.dumps(mapping))
    assert take_joints(take, joint_map=tmp_path / "map.json").shape == (1, 22, 3)
    assert take_joints(take, joint_map=mapping).shape == (1, 22, 3)


def test_a_rig_with_no_legs_is_refused_naming_what_is_missing(tmp_path) -> None:
    names, parents, offsets, t2m = rig("mixamo")
    keep = [j for j, t in enumerate(t2m) if t < 0 or "hip" not in JOINT_NAMES[t] and "knee" not in JOINT_NAMES[t]
            and "ankle" not in JOINT_NAMES[t] and "foot" not in JOINT_NAMES[t]]
    with pytest.raises(JointMapError, match=r"no joint was recognised as left_hip, right_hip, left_knee"):
        guess_joint_map([names[j] for j in keep], [keep.index(parents[j]) if parents[j] >= 0 else -1 for j in keep],
                        offsets[keep])


def test_a_rig_whose_legs_have_no_length_is_refused(tmp_path) -> None:
    names, parents, offsets, t2m = rig("mixamo")
    for j, t in enumerate(t2m):
        if t >= 0 and any(k in JOINT_NAMES[t] for k in ("knee", "ankle", "foot")):
            offsets[j] = 0.0
    write_channels(tmp_path / "flat.bvh", names, parents, offsets * 100, [("Xposition", "Yposition", "Zposition")] +
                   [()] * (len(names) - 1), {}, np.zeros((2, 3)), 1 / 30)
    with pytest.raises(JointMapError, match=r"flat.bvh: the legs .* have no length"):
        take_view(read_take(tmp_path / "flat.bvh"))


def test_bad_files_name_the_file_and_line(tmp_path) -> None:
    write_rig(tmp_path / "ok.bvh", "smpl", frames=5)
    text = (tmp_path / "ok.bvh").read_text()
    (tmp_path / "cut.bvh").write_text(text[: len(text) - 40])
    with pytest.raises(BvhError, match=r"cut.bvh:\d+: motion row has"):
        read_take(tmp_path / "cut.bvh")
    (tmp_path / "zero.bvh").write_text(text.replace("Frame Time: 0.01666667", "Frame Time: 0"))
    with pytest.raises(BvhError, match=r"zero.bvh:\d+: Frame Time must be a positive"):
        read_take(tmp_path / "zero.bvh")
    with pytest.raises(TakeError, match="unknown take format"):
        read_take(tmp_path / "ok.fbx")


def test_the_projects_own_export_and_its_t2m_names_read_as_a_take(tmp_path) -> None:
    from dno.motion.bvh import write_bvh
    from dno.motion.skeleton import PARENTS, fk
    from tests import synth

    joints = synth.motion(20)
    rots = np.broadcast_to(np.eye(3), (20, 22, 3, 3))
    write_bvh(tmp_path / "own.bvh", JOINT_NAMES, PARENTS, synth.offsets(), joints[:, 0], rots, 1 / 20)
    take = read_take(tmp_path / "own.bvh")
    assert take_view(take).joint_map == {n: n for n in JOINT_NAMES}
    np.testing.assert_allclose(take_joints(take), fk(rots, joints[:, 0], synth.offsets()), atol=1e-5)


@pytest.mark.parametrize(("folder", "pattern", "fps"), [("bandai", "dataset-2_walk_normal_00*.bvh.gz", 30),
                                                         ("cmu", "002_0*.bvh.gz", 60)])
def test_real_takes_open_on_their_rigs_and_write_back_unchanged(tmp_path, folder, pattern, fps) -> None:
    path = _mocap(folder, pattern)
    take = read_take(path)
    assert round(take.fps) == fps and take.unit == "cm"
    joints = take_joints(take)
    assert joints.shape == (int((take.num_frames - 1) * 20 / fps) + 1, 22, 3)
    assert 1.2 < np.median(joints[:, 15, 1] - joints[:, [7, 8], 1].min(1)) < 1.8  # head above the ankles
    write_take(tmp_path / "back.bvh.gz", take)
    again = read_take(tmp_path / "back.bvh.gz")
    np.testing.assert_allclose(again.rows(), read_bvh(path).values, atol=0.5e-6)
    assert np.abs(take_joints(again) - joints).max() * 1000 < 0.1  # mm


def test_take_is_immutable_and_states_its_rate(tmp_path) -> None:
    write_rig(tmp_path / "a.bvh", "vicon", frames=31, fps=30)
    take = read_take(tmp_path / "a.bvh")
    assert take.fps == pytest.approx(30) and take.duration_s == pytest.approx(1.0)
    with pytest.raises(AttributeError):
        take.frame_time = 1.0  # type: ignore[misc]


def test_a_takes_arrays_cannot_be_written(tmp_path) -> None:
    write_rig(tmp_path / "a.bvh", "smpl", frames=3)
    take = read_take(tmp_path / "a.bvh")
    with pytest.raises(ValueError, match="read-only"):
        take.values[0, 0] = 1.0
    rows, first = take.rows(), float(take.values[0, 0])
    rows[0, 0] = first + 1.0  # rows() is a copy to work on
    assert take.values[0, 0] == first
