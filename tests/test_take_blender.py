"""Blender as the client: its own BVH importer and exporter against our takes (skipped without Blender)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from dno.motion.take import read_take, take_joints, take_view, write_take
from tests.rigs import write_rig

BLENDER = shutil.which("blender")
SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "blender_bvh.py"
MOCAP = Path(__file__).resolve().parents[2] / "shared" / "mocap"
pytestmark = pytest.mark.skipif(BLENDER is None, reason="Blender is not installed (apt-get install blender)")


def _blender(*args: str) -> None:
    subprocess.run([BLENDER, "-b", "--factory-startup", "--python", str(SCRIPT), "--", *args], check=True,
                   capture_output=True, timeout=600)


def test_blender_sees_our_export_of_a_take_bone_for_bone(tmp_path) -> None:
    write_rig(tmp_path / "source.bvh", "mixamo", frames=24, fps=24, orders=["YXZ"] * 40)
    write_take(tmp_path / "export.bvh", read_take(tmp_path / "source.bvh"))
    _blender("heads", str(tmp_path / "heads.json"), str(tmp_path / "source.bvh"), str(tmp_path / "export.bvh"))
    source, export = json.loads((tmp_path / "heads.json").read_text())["files"]
    assert source["names"] == export["names"] and len(source["heads"]) == 24
    assert np.abs(np.array(source["heads"]) - np.array(export["heads"])).max() < 1e-3  # file units (cm): 0.01 mm


def test_a_file_from_blenders_exporter_reads_as_the_same_motion(tmp_path) -> None:
    write_rig(tmp_path / "source.bvh", "vicon", frames=20, fps=30)
    _blender("export", str(tmp_path / "source.bvh"), str(tmp_path / "from_blender.bvh"))
    ours, theirs = read_take(tmp_path / "source.bvh"), read_take(tmp_path / "from_blender.bvh")
    assert theirs.names == ours.names and theirs.unit == "cm"
    assert take_view(theirs).up[1, 2] == pytest.approx(1.0)  # Blender writes Z up: +Z is taken onto +Y
    np.testing.assert_allclose(take_joints(theirs), take_joints(ours), atol=1e-4)


def test_an_edited_take_in_blender_is_the_source_outside_its_windows_and_on_target_inside(tmp_path,
                                                                                          tiny_prior_file) -> None:
    """A real iClone CMU take (60 fps, CC_Base_* rig, fingers) dragged through the session, exported onto its
    own rig; Blender imports the source and the exports (bench.takes' blender_edit check)."""
    from bench.take_blender import check_edit_in_blender
    from bench.take_drags import measure_source_rig

    source = MOCAP / "cmu" / "005_10.bvh.gz"  # 409 frames (6.8 s): several of the tiny prior's 64-frame windows
    if not source.is_file():
        pytest.skip(f"{source} not found (the shared mocap folder beside the repo)")
    rig = measure_source_rig(str(source), str(tmp_path), str(tiny_prior_file), (0.08, 0.06, 0.05))
    assert rig["objective_reader_cm"] <= 2.0 and rig["roundtrip_reader_mm"] < 1e-6
    edit = rig.pop("edit")
    assert edit["drags"][0]["bone"] == "CC_Base_R_Hand" and 0 < len(edit["outside"]) < rig["native_frames"]
    checked = check_edit_in_blender(BLENDER, *(Path(p) for p in rig["files"]), edit, tmp_path)
    assert checked["frames"] == rig["native_frames"] and checked["bones"] == rig["bones"]
    assert checked["roundtrip_mm"] < 1e-6  # every bone, every frame: the source's values, as Blender reads them
    assert checked["outside_max_mm"] < 1e-6  # outside the edit's windows: the source's own frames
    assert checked["changed_max_mm"] > 50.0  # inside them the hand moved (the drag is 11 cm)
    assert checked["objective_cm"] <= 2.0  # and Blender's hand bone is at the drag's target
