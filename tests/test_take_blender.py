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
