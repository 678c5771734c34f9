"""Scripting: run a Python file against a session.

    python main.py --headless --script edit.py [--open walk.bvh] [--screenshot out.png]
    python -m editing.script edit.py [--open walk.bvh] [--prior runs/prior/last.pt]

The script sees `s` (the Session; on --open FILE it starts with that file), `Session`, `EditConfig`,
`Settings`, `EditError` and `np` — the namespace the GUI console evaluates code in
(`script_namespace`). For example:

    s.drag("right_wrist", frame=40, to=(0.3, 1.6, 0.2))
    s.wait()
    s.undo()
    s.export_bvh("out.bvh")

When the script ends the runner waits for the queued commands and re-raises the first refused one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from editing.motion import EditConfig, EditError, Settings
from editing.session import Session


def script_namespace(session: Session) -> dict:
    """The globals a script or console line runs with."""
    return {"s": session, "session": session, "Session": Session, "EditConfig": EditConfig, "Settings": Settings,
            "EditError": EditError, "np": np, "__name__": "__dno_script__"}


def run_script(path: str | Path, open_path: str | Path | None = None, prior=None, **session_kw) -> Session:
    """Run the script at `path` on a new session (opened on `open_path` if given); returns the session,
    idle, for the caller to read and close."""
    path = Path(path)
    if not path.is_file():
        raise EditError(f"no script at {path}")
    session = Session.open(open_path, prior, **session_kw) if open_path is not None else Session(prior, **session_kw)
    try:
        code = compile(path.read_text(), str(path), "exec")
        exec(code, script_namespace(session))  # running the user's own script is the point
        session.wait()
    except BaseException:
        session.close()
        raise
    return session


def script_joints(path: str | Path, open_path: str | Path | None = None, prior=None) -> np.ndarray | None:
    """Run a script (see run_script), close the session, and return the final motion's joints (F, 22, 3)
    (None if the script left no motion) — what `main.py --headless --script` renders."""
    session = run_script(path, open_path, prior, autosave=False)
    motion = session.motion
    session.close()
    return None if motion is None else motion.joints


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Run a Python script against a DNO Studio editing session.")
    ap.add_argument("script", type=Path)
    ap.add_argument("--open", type=Path, default=None, help="a motion (.bvh, .bvh.gz, .npy) or project (.dno)")
    ap.add_argument("--prior", type=Path, default=None, help="prior file (default assets/prior.pt)")
    args = ap.parse_args(argv)
    try:
        session = run_script(args.script, args.open, args.prior, autosave=False)
    except EditError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    snap = session.snapshot()
    current = snap.labels[snap.index] if snap.labels else "-"
    print(f"{args.script}: {len(snap.labels)} history entries, current: {current}")
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
