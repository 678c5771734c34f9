"""Scripting: a script file runs against a session (editing.script), also through main.py --headless --script."""

from __future__ import annotations

import numpy as np
import pytest

from editing import EditError
from editing.script import run_script, script_namespace
from tests.tiny import tiny_prior

SCRIPT = """
s.configure(max_steps=3, tol_cm=0.0)
s.generate(seed=1, frames=16)
s.drag("right_wrist", frame=8, to=(0.3, 1.2, 0.2))
s.wait()
s.undo()
s.export_bvh(OUT / "out.bvh")
s.export_npy(OUT / "out.npy")
"""


def _script(tmp_path, text: str = SCRIPT):
    path = tmp_path / "edit.py"
    path.write_text(f"from pathlib import Path\nOUT = Path({str(tmp_path)!r})\n" + text)
    return path


def test_a_script_drives_a_session_and_its_exports_follow_the_queue(tmp_path):
    s = run_script(_script(tmp_path), prior=tiny_prior(), autosave=False, threads=1)
    snap = s.snapshot()
    assert len(snap.labels) == 2 and snap.index == 0  # the drag was undone before the export
    assert np.array_equal(np.load(tmp_path / "out.npy"), s.motion.joints)
    assert (tmp_path / "out.bvh").stat().st_mode & 0o777 == 0o644
    assert {"s", "Session", "np", "EditError"} <= set(script_namespace(s))
    s.close()


def test_a_refused_command_in_a_script_is_raised(tmp_path):
    with pytest.raises(EditError, match="no constraint 'drag:x@1'"):
        run_script(_script(tmp_path, "s.generate(frames=16)\ns.remove_constraint('drag:x@1')\n"), prior=tiny_prior(),
                   autosave=False, threads=1)


def test_main_headless_script(tmp_path):
    import main

    prior_file = tmp_path / "tiny.pt"
    tiny_prior().save(prior_file, half=False)
    assert main.main(["--headless", "--script", str(_script(tmp_path)), "--prior", str(prior_file)]) == 0
    assert (tmp_path / "out.bvh").exists()
