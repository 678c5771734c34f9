"""Killing the process during an edit loses no committed edit: a real subprocess, SIGKILL, recover."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from editing import Session, find_recoverable

ROOT = Path(__file__).resolve().parent.parent

CHILD = textwrap.dedent("""
    import json, sys, threading, time
    from editing import EditConfig, Session, Settings

    s = Session(sys.argv[2], settings=Settings(ddim_steps=2, edit=EditConfig(max_steps=3, tol_cm=0.0)), threads=1)
    s.generate(seed=2, frames=12)
    for k in range(int(sys.argv[1])):
        s.drag("right_wrist", 5, (0.1 * k, 1.1, 0.2))
        s.wait()  # committed and autosaved
        print(json.dumps({"labels": list(s.snapshot().labels), "z": s.history.current.z.tolist()}), flush=True)
    s.configure(max_steps=10**9)  # an edit that never finishes
    started = threading.Event()
    s.add_listener(lambda e: started.set() if e.kind == "step" and e.snapshot.step > 2 else None)
    s.drag("head", 3, (0.0, 1.7, 0.3))
    started.wait()
    print("editing", flush=True)
    time.sleep(120)
""")


def _run_and_kill(tmp_path: Path, prior_file: Path, commits: int) -> dict:
    """Start the child on the prior saved at `prior_file`, wait until its last edit streams, SIGKILL it;
    returns its last committed state."""
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DNO_STUDIO_AUTOSAVE": str(tmp_path / "autosave")}
    child = subprocess.Popen([sys.executable, str(script), str(commits), str(prior_file)], cwd=ROOT, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [child.stdout.readline() for _ in range(commits + 1)]
        assert lines[-1].strip() == "editing", child.stderr.read() if child.poll() is not None else lines
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(30) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stdout.close()
        child.stderr.close()
    return json.loads(lines[-2])


def test_a_killed_session_is_recovered_from_its_autosave_with_every_committed_edit(tmp_path, tiny_prior,
                                                                                   tiny_prior_file):
    last = _run_and_kill(tmp_path, tiny_prior_file, commits=3)
    found = find_recoverable(tmp_path / "autosave")
    assert len(found) == 1 and list(found[0].labels) == last["labels"] and found[0].project is None
    s = Session.recover(found[0].path, tiny_prior, threads=1, autosave=tmp_path / "recovered.dno.autosave")
    s.wait()
    assert list(s.snapshot().labels) == last["labels"] and len(last["labels"]) == 4
    assert np.array_equal(s.history.current.z, np.asarray(last["z"], np.float32))  # the very latent
    assert np.all(np.isfinite(s.motion.joints))
    s.undo()
    s.wait()
    assert s.snapshot().index == 2
    s.close()  # a clean close removes both the recovered autosave and its own
    assert find_recoverable(tmp_path / "autosave") == [] and not (tmp_path / "recovered.dno.autosave").exists()


def orphan(path: Path) -> Path:
    """The project file at `path` made an autosave left behind by a process that has exited (its meta's pid,
    the name `path` + ".autosave"; the project file itself removed). Returns the autosave's path."""
    import zipfile

    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    with zipfile.ZipFile(path) as zf:
        files = {n: zf.read(n) for n in zf.namelist()}
    doc = json.loads(files["project.json"])
    doc.setdefault("meta", {})["pid"] = int(done.stdout)
    files["project.json"] = json.dumps(doc).encode()
    out = path.with_name(path.name + ".autosave")
    with zipfile.ZipFile(out, "w") as zf:
        for n, data in files.items():
            zf.writestr(n, data)
    path.unlink()
    return out


def test_describe_tells_autosaves_apart_and_discard_refuses_a_live_sessions(tmp_path, tiny_session):
    import zipfile

    import pytest

    from editing import EditError
    from editing.autosave import Recoverable, describe, discard

    s = tiny_session()
    s.generate(seed=1, frames=16)
    s.save(tmp_path / "left.dno")
    s.wait()
    orphan(tmp_path / "left.dno")
    (r,) = find_recoverable(tmp_path)
    line = describe(r)
    assert line.startswith("untitled, saved ") and line.endswith("1 entry, last: generate motion (seed 1, 16 frames)")
    live = tmp_path / "live" / "mine.dno.autosave"  # owned by this (running) process
    live.parent.mkdir()
    with zipfile.ZipFile(live, "w") as zf:
        zf.writestr("project.json", json.dumps({"meta": {"pid": os.getpid()}, "entries": []}))
    with pytest.raises(EditError, match="running session"):
        discard(Recoverable(live, None, os.getpid(), 0.0, ()))
    assert live.exists()
    empty = tmp_path / "empty" / "untitled.dno.autosave"  # a session killed before its first commit
    empty.parent.mkdir()
    with zipfile.ZipFile(empty, "w") as zf:
        zf.writestr("project.json", json.dumps({"meta": {"pid": -1}, "entries": []}))
    assert find_recoverable(empty.parent) == []  # nothing to recover: not offered
    discard(r)
    assert not r.path.exists() and find_recoverable(tmp_path) == []
