"""bench.app's `tasks` scenario: in-between and blend as the Tasks panel runs them (app.panels.tasks._run,
what its buttons call), the UI drawing frames while they run. Per task: `median_s` from the call to the
commit, and `keys_cm` on the motion the viewport then shows: an in-between's worse key pose's RMS error
(its keys are the motion's own first and last poses, as the button uses), a blend's RMS error over the
frames outside its transition against both motions (the second one a file of the motion's first frames)."""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from app.headless import HeadlessStudio
from app.panels import tasks as panel
from dno.motion.skeleton import CM_PER_M
from dno.optim.tasks import align_after, blend_transition

TRIALS = 3  # seeds of each task
BLEND_FRAMES = 40  # frames of the file a blend appends: the current motion's first ones
BLEND_WINDOW = 10  # the Tasks panel's default transition


def _rms_cm(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))) * CM_PER_M)


def _timed(hs: HeadlessStudio, start: Callable[[], None], frame: Callable, timeout: float) -> float:
    """Seconds from `start()` (a panel call) until the session has committed, drawing UI frames meanwhile."""
    s = hs.state
    t0 = time.perf_counter()
    start()
    end = t0 + timeout
    while time.perf_counter() < end and (s.session.busy or s.snap is None or s.snap.busy):
        frame(hs, [])
    done = time.perf_counter() - t0
    hs.settle(timeout)
    return done


def tasks(hs: HeadlessStudio, frame: Callable, timeout: float) -> dict:
    """The in-between and blend of the Tasks panel on the current motion, TRIALS seeds each (each undone)."""
    s, f = hs.state, panel.form(hs.state)
    before = np.array(s.session.motion.joints)
    lo, hi = blend_transition(len(before), BLEND_WINDOW)
    target = np.concatenate([before, align_after(before[None], before[None, :BLEND_FRAMES])[0]])
    outside = np.r_[0:lo, hi:len(target)]
    rows: dict[str, list] = {"inbetween": [], "blend": []}
    with tempfile.TemporaryDirectory() as tmp:
        other = str(Path(tmp) / "other.npy")
        np.save(other, before[:BLEND_FRAMES])
        f.count, f.blend_window = 1, BLEND_WINDOW
        for k in range(TRIALS):
            f.seed = k
            seconds = _timed(hs, lambda: panel._run(s, f, "in-between", lambda seed, n: s.session.inbetween(
                seed=seed, count=n)), frame, timeout)
            shown, info = np.array(s.session.motion.joints), s.session.history.current.info
            rows["inbetween"].append({"seconds": round(seconds, 3), "keys_cm": round(max(
                _rms_cm(shown[i], before[i]) for i in (0, -1)), 4), "reason": info.get("reason"),
                "warp_cm": info.get("warp_cm")})
            s.session.undo()
            hs.settle(timeout)
            seconds = _timed(hs, lambda: panel._run(s, f, "blend", lambda seed, n: s.session.blend(
                other, f.blend_window, seed, n)), frame, timeout)
            shown, info = np.array(s.session.motion.joints), s.session.history.current.info
            rows["blend"].append({"seconds": round(seconds, 3), "keys_cm": round(_rms_cm(
                shown[outside], target[outside]), 4), "reason": info.get("reason"), "warp_cm": info.get("warp_cm")})
            s.session.undo()
            hs.settle(timeout)
    return {kind: {"median_s": round(float(np.median([r["seconds"] for r in r_])), 3),
                   "keys_cm": round(float(np.median([r["keys_cm"] for r in r_])), 4), "trials": r_}
            for kind, r_ in rows.items()}
