"""Smoke test of the real glfw window: the test starts its own Xvfb, the editor opens on it (a
subprocess, so glfw's process-wide state stays out of pytest), a synthetic drag goes through the
window's event path, and the window's framebuffer is saved as a PNG."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def xvfb():
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb, or `make debs` as root): the window smoke test "
                    "needs a virtual X display")
    read, write = os.pipe()
    proc = subprocess.Popen([exe, "-displayfd", str(write), "-screen", "0", "1400x900x24", "-nolisten", "tcp"],
                            pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    with os.fdopen(read) as f:
        number = f.readline().strip()  # Xvfb writes its display number once it accepts clients
    if not number:
        proc.kill()
        pytest.fail("Xvfb did not start")
    yield f":{number}"
    proc.terminate()
    proc.wait(10)


def test_the_window_opens_types_in_the_console_drags_a_joint_and_saves_a_screenshot(xvfb, tmp_path, tiny_prior_file):
    out = tmp_path / "window.png"
    env = {**os.environ, "DISPLAY": xvfb, "PYTHONPATH": str(ROOT), "DNO_STUDIO_CONFIG": str(tmp_path / "cfg"),
           "DNO_STUDIO_AUTOSAVE": str(tmp_path / "autosave")}
    env.pop("WAYLAND_DISPLAY", None)
    run = subprocess.run([sys.executable, "-m", "app.smoke", "--prior", str(tiny_prior_file), "--out", str(out)],
                         env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["constraints"] == ["drag:right_wrist@0"] and result["labels"][-1] == "drag right_wrist @ 0"
    typing = result["typing"]  # typed into the console before the drag: code ran, no shortcut fired
    assert typing["unchanged"], typing["after"]
    assert typing["console"] == [">>> print(22)  # f k p 1 2 3", "22"]
    rgb = np.asarray(Image.open(out).convert("RGB"))
    assert rgb.shape == (result["size"][1], result["size"][0], 3)
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 500  # the UI and the shaded character, not a blank window


def test_the_window_opens_a_long_take_drags_undoes_and_exports_it_onto_its_rig(xvfb, tmp_path, tiny_prior_file,
                                                                                bandai_take):
    from dno.motion.take import read_take

    out, export = tmp_path / "take.png", tmp_path / "take_out.bvh"
    env = {**os.environ, "DISPLAY": xvfb, "PYTHONPATH": str(ROOT), "DNO_STUDIO_CONFIG": str(tmp_path / "cfg"),
           "DNO_STUDIO_AUTOSAVE": str(tmp_path / "autosave")}
    env.pop("WAYLAND_DISPLAY", None)
    run = subprocess.run([sys.executable, "-m", "app.smoke", "--prior", str(tiny_prior_file), "--out", str(out),
                          "--open", str(bandai_take), "--export", str(export)],
                         env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert [c for c in result["edited"]["constraints"] if c.startswith("drag:right_wrist")], result["edited"]
    assert result["constraints"] == [] and result["exported"] == str(export)  # Ctrl+Z took the drag back
    source, written = read_take(bandai_take), read_take(export)
    assert written.names == source.names and written.frame_time == source.frame_time
    assert np.abs(written.values.astype(np.float64) - source.values).max() < 1e-3  # undone: the source's values
