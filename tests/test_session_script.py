"""Scripting: a script file runs against a session (editing.script), also through main.py --headless --script."""

from __future__ import annotations

import numpy as np
import pytest

from dno.motion.bvh import read_bvh
from dno.motion.skeleton import JOINT_NAMES
from editing import EditError, Session
from editing.script import run_script, script_namespace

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


def _bvh_joints(path) -> np.ndarray:
    """The joint positions (F, 22, 3) in metres a BVH file's skeleton and motion give, in JOINT_NAMES order."""
    bvh = read_bvh(path)
    return bvh.global_positions()[:, [bvh.names.index(n) for n in JOINT_NAMES]]


def test_a_script_drives_a_session_and_its_exports_follow_the_queue(tmp_path, tiny_prior):
    s = run_script(_script(tmp_path), prior=tiny_prior, autosave=False, threads=1)
    snap = s.snapshot()
    assert len(snap.labels) == 2 and snap.index == 0  # the drag was undone before the export
    exported = np.load(tmp_path / "out.npy")
    assert exported.shape == (16, 22, 3) and np.array_equal(exported, s.motion.joints)
    assert np.abs(_bvh_joints(tmp_path / "out.bvh") - exported).max() < 0.01  # metres: the same motion
    assert (tmp_path / "out.bvh").stat().st_mode & 0o777 == 0o644
    assert {"s", "Session", "np", "EditError"} <= set(script_namespace(s))
    s.redo()
    s.wait()
    assert np.abs(s.motion.joints - exported).max() > 0.05  # the dragged motion, which was not exported
    s.close()


def test_a_refused_command_in_a_script_is_raised(tmp_path, tiny_prior):
    with pytest.raises(EditError, match="no constraint 'drag:x@1'"):
        run_script(_script(tmp_path, "s.generate(frames=16)\ns.remove_constraint('drag:x@1')\n"), prior=tiny_prior,
                   autosave=False, threads=1)


def test_main_headless_script(tmp_path, tiny_prior, tiny_prior_file):
    import main

    assert main.main(["--headless", "--script", str(_script(tmp_path)), "--prior", str(tiny_prior_file)]) == 0
    # what the script exported is the generated motion (its drag undone), as a session here generates it
    with Session(tiny_prior, autosave=False, threads=1) as reference:
        reference.generate(seed=1, frames=16)
        reference.wait()
        expected = reference.motion.joints
    exported = np.load(tmp_path / "out.npy")
    assert exported.shape == (16, 22, 3)
    assert np.abs(exported - expected).max() < 1e-4  # another torch thread count: float32 rounding only
    assert np.abs(_bvh_joints(tmp_path / "out.bvh") - expected).max() < 0.01


def test_a_session_the_script_opens_itself_is_finished_before_the_runner_returns(tmp_path, tiny_prior, tiny_prior_file):
    """`t = Session.open(...); t.export_bvh(...)` used to exit 0 having written nothing: the runner only
    waited for its own session."""
    from editing.script import main as script_main

    with Session(tiny_prior, autosave=False, threads=1) as source:
        source.generate(seed=2, frames=24)
        source.export_npy(tmp_path / "take.npy")
        source.wait()
    text = (f"t = Session.open(OUT / 'take.npy', {str(tiny_prior_file)!r}, autosave=False)\n"
            f"t.configure(fit_steps=2)\nt.export_bvh(OUT / 'out.bvh')\n")
    assert script_main([str(_script(tmp_path, text)), "--prior", str(tiny_prior_file)]) == 0
    assert _bvh_joints(tmp_path / "out.bvh").shape == (24, 22, 3)
    assert not [x for x in Session.live() if x.prior is not tiny_prior]  # the script's own session was closed


def test_a_refusal_on_a_session_the_script_opened_exits_non_zero(tmp_path, tiny_prior_file, capsys):
    from editing.script import main as script_main

    text = (f"t = Session.open(OUT / 'missing.bvh', {str(tiny_prior_file)!r}, autosave=False)\n"
            f"t.export_bvh(OUT / 'out.bvh')\n")
    assert script_main([str(_script(tmp_path, text)), "--prior", str(tiny_prior_file)]) == 1
    assert "missing.bvh" in capsys.readouterr().err
    assert not (tmp_path / "out.bvh").exists()


def test_a_session_is_a_context_manager_that_closes(tiny_prior):
    with Session(tiny_prior, autosave=False, threads=1) as s:
        assert s in Session.live()
    assert s not in Session.live()
    with pytest.raises(EditError, match="closed"):
        s.generate(frames=16)
