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

When the script ends the runner waits for the queued commands of `s` and of every session the script
opened itself (`t = Session.open("take.bvh"); t.export_bvh("out.bvh")` writes its file), closes the
latter, and re-raises the first refused command: `python -m editing.script` then exits 1.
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
    idle, for the caller to read and close.

    Every other session the script opened (`Session.open(...)`, `Session(...)`) and left open is
    waited for and closed before this returns, so what it queued (an export, a save) is done; the
    first refused command of any of them is raised (an EditError naming the session's file)."""
    path = Path(path)
    if not path.is_file():
        raise EditError(f"no script at {path}")
    before = set(Session.live())
    session = Session.open(open_path, prior, **session_kw) if open_path is not None else Session(prior, **session_kw)
    try:
        code = compile(path.read_text(), str(path), "exec")
        exec(code, script_namespace(session))  # running the user's own script is the point
    except BaseException:
        for x in [session, *_opened_since(before, session)]:
            x.close()
        raise
    finish_sessions([session, *_opened_since(before, session)], close_others=session)
    return session


def _opened_since(before: set[Session], runner: Session) -> list[Session]:
    return [x for x in Session.live() if x not in before and x is not runner]


def finish_sessions(sessions: list[Session], close_others: Session | None = None) -> None:
    """Wait for every session's queued work (each in turn), close all but `close_others`, and raise the
    first refusal any of them reported."""
    errors: list[EditError] = []
    for x in sessions:
        try:
            x.wait()
        except EditError as e:
            errors.append(e)
        if x is not close_others:
            x.close()
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        if close_others is not None:
            close_others.close()
        raise EditError(f"{errors[0]}{more}") from errors[0]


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
