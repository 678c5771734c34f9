"""ASF/AMC takes (dno.motion.asf)."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from dno.motion.asf import parse_asf
from dno.motion.take import TakeError, read_take, take_joints, take_view, write_take

HDM = Path(__file__).resolve().parents[1].parent / "shared" / "mocap" / "hdm05"

ASF = """# a two-bone leg
:version 1.10
:name test
:units
  mass 1.0
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name lfemur
     direction 0 -1 0
     length 10
     axis 0 0 0 XYZ
    dof rx ry rz
    limits (-160.0 20.0)
           (-70.0 70.0)
           (-60.0 70.0)
  end
  begin
     id 2
     name ltibia
     direction 0 0 1
     length 5
     axis 0 0 90 XYZ
    dof rx
  end
:hierarchy
  begin
    root lfemur
    lfemur ltibia
  end
"""
AMC = """#!OML:ASF test.asf
:FULLY-SPECIFIED
:DEGREES
1
root 0 20 0 0 0 0
lfemur 0 0 0
ltibia 0
2
root 1 20 0 0 0 0
lfemur 90 0 0
ltibia 90
"""


def _write(tmp_path: Path, asf: str = ASF, amc: str = AMC, name: str = "test_walk_120.amc") -> Path:
    (tmp_path / "test.asf").write_text(asf)
    (tmp_path / name).write_text(amc)
    return tmp_path / name


def test_an_amc_take_has_the_formats_exact_kinematics(tmp_path) -> None:
    take = read_take(_write(tmp_path))  # finds test.asf beside it by name
    assert take.names == ("root", "lfemur", "ltibia") and take.parents == (-1, 0, 1)
    assert take.fps == 120 and take.metres_per_unit == pytest.approx(0.0254 / 0.45) and take.kind == "amc"
    pos, glob = take.global_transforms()
    ankle = pos[:, 2] + np.einsum("fij,j->fi", glob[:, 2], take.end_sites[2])
    # frame 0: rest; frame 1: the femur pitches 90° about X (down → -Z), the tibia turns 90° about its
    # own axis, C = Rz(90): about the femur's Y, taking its +Z direction to +X.
    np.testing.assert_allclose(pos[0], [[0, 20, 0], [0, 20, 0], [0, 10, 0]], atol=1e-9)
    np.testing.assert_allclose(ankle[0], [0, 10, 5], atol=1e-9)
    np.testing.assert_allclose(pos[1], [[1, 20, 0], [1, 20, 0], [1, 20, -10]], atol=1e-9)
    np.testing.assert_allclose(ankle[1], [6, 20, -10], atol=1e-9)


def test_an_amc_take_writes_as_bvh_on_its_own_skeleton(tmp_path) -> None:
    take = read_take(_write(tmp_path), asf=tmp_path / "test.asf")
    write_take(tmp_path / "leg.bvh", take)
    back = read_take(tmp_path / "leg.bvh", unit=take.metres_per_unit)
    assert back.names == take.names and back.fps == pytest.approx(120)
    np.testing.assert_allclose(back.global_transforms()[0], take.global_transforms()[0], atol=1e-5)


BROKEN_AMC = [
    (AMC.replace("ltibia 90\n", "ltibia\n"), r"21 numbers where 2 frames of 11 are due"),
    (AMC.replace("ltibia 90\n", ""), r"bone lines over 2 frames"),
    (AMC.replace("lfemur 90 0 0", "lfemur nan 0 0"), r"frame 2 holds a non-finite value"),
    (AMC.replace("ltibia 0\n", "rtibia 0\n").replace("ltibia 90\n", "rtibia 90\n"), r"\['rtibia'\] are not in the ASF"),
    (AMC.split("1\n")[0], r"no frames"),
    (AMC.replace("lfemur 90 0 0\nltibia 90", "ltibia 90\nlfemur 90 0 0"), r"frame 2 lists its bones differently"),
]


@pytest.mark.parametrize(("amc", "message"), BROKEN_AMC)
def test_broken_amc_files_name_the_file_and_frame(tmp_path, amc: str, message: str) -> None:
    with pytest.raises(TakeError, match=message) as info:
        read_take(_write(tmp_path, amc=amc))
    assert "test_walk_120.amc" in str(info.value)


def test_broken_asf_files_and_a_missing_skeleton_are_refused(tmp_path) -> None:
    with pytest.raises(TakeError, match=r"test.asf:\d+: the hierarchy names a bone 'lknee'"):
        read_take(_write(tmp_path, asf=ASF.replace("lfemur ltibia", "lfemur lknee")))
    with pytest.raises(TakeError, match=r"test.asf: no :bonedata"):
        parse_asf(ASF.split(":bonedata")[0], "test.asf")
    (tmp_path / "other.asf").write_text(ASF)
    (tmp_path / "x_1.amc").write_text(AMC)
    with pytest.raises(TakeError, match=r"x_1.amc: which skeleton\? 2 .asf files .* pass asf="):
        read_take(tmp_path / "x_1.amc")


def test_real_hdm05_takes_open_map_and_write_back(tmp_path) -> None:
    takes = sorted(HDM.glob("HDM_bd_*_120.amc.gz"))
    if not takes:
        pytest.skip(f"{HDM} not found (the shared mocap folder beside the repo)")
    take = read_take(takes[0])
    assert take.fps == 120 and take.unit == "cmu"
    view = take_view(take)
    assert view.joint_map["left_shoulder"] == "lhumerus" and view.joint_map["right_knee"] == "rtibia"
    joints = take_joints(take, view=view)
    assert 1.2 < (joints[0, 15, 1] - joints[0, [7, 8], 1].min()) < 1.8  # standing at the start: head over ankles
    with gzip.open(takes[0], "rt", errors="replace") as f:
        frames = sum(1 for line in f if line.strip().isdigit())
    assert take.num_frames == frames
    write_take(tmp_path / "hdm.bvh", take)
    back = take_joints(read_take(tmp_path / "hdm.bvh"), view=view)
    assert np.abs(back - joints).max() * 1000 < 0.1  # mm


def test_an_amc_take_writes_back_as_amc_for_its_asf(tmp_path) -> None:
    take = read_take(_write(tmp_path))
    write_take(tmp_path / "again_120.amc", take)
    text = (tmp_path / "again_120.amc").read_text()
    assert "lfemur 90.000000 0.000000 0.000000" in text and "ltibia 90.000000" in text
    again = read_take(tmp_path / "again_120.amc", asf=tmp_path / "test.asf")
    np.testing.assert_allclose(again.global_transforms()[0], take.global_transforms()[0], atol=1e-5)


def test_real_hdm05_amc_round_trips_through_amc(tmp_path) -> None:
    takes = sorted(HDM.glob("HDM_bd_*_120.amc.gz"))
    if not takes:
        pytest.skip(f"{HDM} not found (the shared mocap folder beside the repo)")
    take = read_take(takes[0])
    write_take(tmp_path / "HDM_bd_again_120.amc.gz", take)
    again = read_take(tmp_path / "HDM_bd_again_120.amc.gz", asf=take.meta["asf"])
    assert again.names == take.names and again.num_frames == take.num_frames
    assert np.abs(take_joints(again) - take_joints(take)).max() * 1000 < 0.1  # mm
