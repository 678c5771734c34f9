"""Issue 17's file formats that tests/test_take.py does not reach: every frame rate opening in the session at
its own rate, position channels on every joint (stretching bones), CMU / cgspeed naming through the take
reader, and Mixamo files written by Blender's own exporter (Z up, inches, 24 / 25 / 50 fps). Every file is
built in the test's tmp dir (tests/rigs.py's writer, or Blender's exporter from one)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from dno.motion.bvh import forward_kinematics, write_bvh
from dno.motion.bvh_write import euler_degrees, write_channels
from dno.motion.joint_map import CMU_MAP
from dno.motion.retarget import UNITS
from dno.motion.skeleton import JOINT_NAMES
from dno.motion.take import read_take, take_joints, take_view
from editing import Session
from tests.rigs import motion, rig, write_rig
from tests.test_retarget import CMU_SKELETON
from tests.test_take import EXACT

BLENDER = shutil.which("blender")
SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "blender_bvh.py"
INCH_PER_M = 1 / 0.0254


def _open(path: Path, prior) -> Session:
    """A session on the take at `path` (as a take whatever its length), ready to edit."""
    s = Session.open(path, prior, autosave=False, as_take=True, threads=1)
    s.wait()
    return s


@pytest.mark.parametrize("fps", [24, 25, 50, 100, 120])
def test_every_frame_rate_opens_in_the_session_at_its_own_rate(tmp_path, tiny_prior, fps: int) -> None:
    frames = 2 * fps + 1  # 2 s
    truth = write_rig(tmp_path / f"take_{fps}.bvh", "mixamo", frames=frames, fps=fps, unit_per_m=INCH_PER_M)
    with _open(tmp_path / f"take_{fps}.bvh", tiny_prior) as s:
        assert s.rig.fps == fps and s.motion.frames == frames  # the file's frames, at its rate
        np.testing.assert_allclose(s.motion.joints[:, EXACT], truth[:, EXACT], atol=5e-5)
    view20 = take_joints(read_take(tmp_path / f"take_{fps}.bvh"))  # the prior's 20 fps view: 2 s is 41 frames
    assert view20.shape == (41, 22, 3)
    both = [k for k in range(41) if (k * fps) % 20 == 0]  # 20 fps frames that fall on a native frame
    np.testing.assert_allclose(view20[both][:, EXACT], truth[[k * fps // 20 for k in both]][:, EXACT], atol=5e-5)


def test_position_channels_on_every_joint_move_the_joints(tmp_path) -> None:
    """Six channels on every joint (as Bandai writes them), the forearms stretching over the take: the joints
    follow the position channels, not the OFFSETs."""
    names, parents, offsets, t2m = rig("vicon")
    frames = 40
    root, rots = motion(len(names), frames, seed=4)
    translations = np.broadcast_to(offsets, (frames, *offsets.shape)).copy()
    translations[:, 0] = root
    stretch = 1.0 + 0.3 * np.sin(np.linspace(0, np.pi, frames))
    for side in ("left", "right"):
        translations[:, t2m.index(JOINT_NAMES.index(f"{side}_wrist"))] *= stretch[:, None]
    truth, _ = forward_kinematics(parents, translations, rots)
    channels = [("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")] * len(names)
    blocks = [np.concatenate([translations[:, j] * 100, euler_degrees(rots[:, j], "ZXY")], axis=1)
              for j in range(len(names))]
    write_channels(tmp_path / "six.bvh", names, parents, offsets * 100, channels, {}, np.concatenate(blocks, axis=1),
                   1 / 60)
    joints = take_joints(read_take(tmp_path / "six.bvh"), fps=60)
    mapped = [t2m.index(t) for t in EXACT]
    np.testing.assert_allclose(joints[:, EXACT], truth[:, mapped], atol=5e-5)
    wrist = JOINT_NAMES.index("right_wrist")
    elbow = JOINT_NAMES.index("right_elbow")
    forearm = np.linalg.norm(joints[:, wrist] - joints[:, elbow], axis=-1)
    assert forearm.max() > 1.25 * forearm.min()  # the stretch is there, as the channels say


def test_a_cmu_cgspeed_take_maps_by_its_built_in_map(tmp_path) -> None:
    names = [n for n, _, _ in CMU_SKELETON]
    parents = [names.index(p) if p else -1 for _, p, _ in CMU_SKELETON]
    offsets = np.array([o for _, _, o in CMU_SKELETON], dtype=float)
    frames = 61
    rots = np.broadcast_to(np.eye(3), (frames, len(names), 3, 3))
    root = np.stack([np.zeros(frames), np.full(frames, 17.0), np.linspace(0, 10, frames)], axis=1)
    write_bvh(tmp_path / "cgspeed.bvh", names, parents, offsets, root, rots, 1 / 120)  # unit "m": values as given
    take = read_take(tmp_path / "cgspeed.bvh")
    assert take.unit == "cmu" and take.fps == pytest.approx(120)
    assert take_view(take).joint_map == CMU_MAP
    joints = take_joints(take)
    assert joints.shape == (11, 22, 3)
    stature = joints[:, JOINT_NAMES.index("head"), 1] - joints[:, JOINT_NAMES.index("left_ankle"), 1]
    np.testing.assert_allclose(stature, (2 + 2 + 1.7 + 1.7 + 1.8 + 7.4 + 7.5) * UNITS["cmu"], atol=1e-5)
    np.testing.assert_allclose(joints[-1, 0] - joints[0, 0], [0, 0, 10 * UNITS["cmu"]], atol=1e-5)


@pytest.mark.skipif(BLENDER is None, reason="Blender is not installed (apt-get install blender)")
def test_mixamo_takes_from_blenders_exporter_open_z_up_in_inches_at_their_rates(tmp_path, tiny_prior) -> None:
    rates = (24, 25, 50)
    truths, pairs = {}, []
    for fps in rates:
        truths[fps] = write_rig(tmp_path / f"ours_{fps}.bvh", "mixamo", frames=fps + 1, fps=fps,
                                unit_per_m=INCH_PER_M, orders=["ZXY", "YXZ", "XYZ", "ZYX"] * 10, seed=fps)
        pairs += [str(tmp_path / f"ours_{fps}.bvh"), str(tmp_path / f"blender_{fps}.bvh")]
    subprocess.run([BLENDER, "-b", "--factory-startup", "--python", str(SCRIPT), "--", "export", *pairs], check=True,
                   capture_output=True, timeout=600)
    for fps in rates:
        take = read_take(tmp_path / f"blender_{fps}.bvh")
        assert take.names == read_take(tmp_path / f"ours_{fps}.bvh").names and take.names[0] == "mixamorig:Hips"
        assert take.unit == "inch" and take.fps == pytest.approx(fps, rel=1e-4) and take.num_frames == fps + 1
        assert take_view(take).up[1, 2] == pytest.approx(1.0)  # Blender's Z up read as Y up
        with _open(tmp_path / f"blender_{fps}.bvh", tiny_prior) as s:
            assert s.rig.fps == fps and s.motion.frames == fps + 1
            np.testing.assert_allclose(s.motion.joints[:, EXACT], truths[fps][:, EXACT], atol=2e-4)
