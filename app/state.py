"""The editor's one state object. Panels are functions of it; the viewport controller and the
shortcuts change it; each frame it polls the session's newest snapshot (never waiting on torch).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from app.host import Host
from app.messages import Messages, readable, readable_session_error
from app.recent import Prefs
from render import Camera

log = logging.getLogger(__name__)


@dataclass
class View:
    """What the viewport shows besides the pose."""

    ghost: bool = True
    onion: bool = False
    onion_count: int = 3
    onion_step: int = 3
    motion_paths: bool = False
    trajectory: bool = True
    handles: bool = True
    gizmo: bool = True  # the translate gizmo on the selected joint
    adaptive: bool = True  # render the 3D view smaller while it moves (app.panels.viewport)
    follow: bool = False


@dataclass
class LossTrace:
    """The loss curve of the running (or last) optimisation, one point per seen step."""

    job: str = ""
    steps: list[int] = field(default_factory=list)
    total: list[float] = field(default_factory=list)
    criterion: list[float] = field(default_factory=list)

    def add(self, progress) -> None:
        """Add a step's `Snapshot.last_step` (an editing.StepProgress: plain numbers) once."""
        if self.steps and progress.step <= self.steps[-1]:
            return
        self.steps.append(progress.step)
        self.total.append(progress.total)
        self.criterion.append(progress.criterion)


TASK_LABELS = ("generate", "import", "in-between", "blend", "complete", "refine", "opened", "recover")


def _new_motion(old, snap) -> bool:
    """Whether the committed motion is a new one (a task, an import, a project), not an edit of the last."""
    if old is None or old.motion is None:
        return True
    if old.motion.frames != snap.motion.frames:
        return True
    if snap.serial == old.serial or not snap.labels or snap.index < 0:
        return False
    return snap.labels[snap.index].startswith(TASK_LABELS) and snap.index == len(snap.labels) - 1


@dataclass
class Result:
    """How the last job ended, for the optimizer panel."""

    job: str
    objective_cm: float | None
    steps: int
    seconds: float


@dataclass
class AppState:
    """Everything the editor knows besides the session's document."""

    host: Host
    camera: Camera = field(default_factory=lambda: Camera(target=(0.0, 0.9, 0.0), distance=4.5))
    playhead: float = 0.0
    playing: bool = False
    loop: bool = True
    speed: float = 1.0
    range: tuple[int, int] | None = None  # selected frames (first, last) for range edits
    hold_range: bool = False  # drags hold the target over the selected range
    tool: str = "drag"  # "drag" | "path" | "obstacle"
    selected: int | None = None
    hovered: int | None = None
    view: View = field(default_factory=View)
    messages: Messages = field(default_factory=Messages)
    snap: object | None = None  # the newest editing.Snapshot
    loss: LossTrace = field(default_factory=LossTrace)
    result: Result | None = None
    ghost: np.ndarray | None = None  # joints (F, J, 3) of the motion before the running/last edit
    draft_path: np.ndarray | None = None  # (N, 3) ground points of a path being drawn
    draft_obstacle: tuple[tuple[float, float], float] | None = None  # ((x, z), radius) being sized
    panels: dict[str, object] = field(default_factory=dict)  # each panel's own form values, by panel
    requests: set[str] = field(default_factory=set)  # UI requests from shortcuts ("open", "save")
    prefs: Prefs = field(default_factory=Prefs)  # remembered between runs (app.recent)
    focused: str | None = None  # the panel with keyboard focus this frame (set while the panels draw)
    rects: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)  # app.panels.common.record
    quit: bool = False
    failed: bool = False  # whether the last `act` was refused
    _seen: int = -1
    _job_started: float = 0.0
    _series_started: float = 0.0  # when the running task's first seed started
    _was_busy: bool = False

    # --- the session ----------------------------------------------------------------------------

    @property
    def session(self):
        return self.host.session

    @property
    def rig(self):
        """The session's `editing.rig.Rig` (joint names, parents, fps, ...); None while it loads."""
        return None if self.session is None else self.session.rig

    def act(self, what: str, fn: Callable, *args, **kw):
        """Call a session method; a refused command becomes a dismissable message, never a crash.
        Returns what the method returned (None if it failed; `failed` tells which)."""
        self.failed = True
        if self.session is None:
            self.messages.error("The editor is still loading the prior; try again in a moment")
            return None
        try:
            result = fn(*args, **kw)
        except Exception as e:  # noqa: BLE001 — EditError and anything unexpected alike
            self.messages.error(readable(what, e))
            return None
        self.failed = False
        return result

    def poll(self) -> None:
        """Read the session's newest snapshot (cheap, never blocks on torch) and update what follows it."""
        if self.session is None:
            return
        snap = self.session.snapshot()
        if snap.version == self._seen:
            return
        self._seen, old = snap.version, self.snap
        self.snap = snap
        if snap.error and (old is None or old.error != snap.error):
            self.messages.error(readable_session_error(snap.error))
        self._follow_job(old, snap)
        if snap.motion is not None and _new_motion(old, snap):
            self.frame_pose(np.asarray(snap.motion.joints[min(self.frame, snap.motion.frames - 1)]))
        motion = snap.shown
        if motion is not None and self.ghost is not None and len(self.ghost) != motion.frames:
            self.ghost = None
        if motion is not None and self.range is not None:
            a, b = self.range
            self.range = (min(a, motion.frames - 1), min(b, motion.frames - 1))

    def frame_pose(self, pose: np.ndarray, room: float = 1.6) -> None:
        """Aim the camera at a pose (J, 3) with `room` around it, keeping the camera's angles."""
        pts = np.concatenate([pose, pose[:1] * np.array([1.0, 0.0, 1.0])])  # and the floor under the root
        self.camera = self.camera.framing(pts, margin=1.3).zoom(room)

    def frame_motion(self, joints: np.ndarray) -> None:
        """Aim the camera at the whole motion (F, J, 3), keeping its angles: every frame in view."""
        pts = joints[:: max(1, len(joints) // 24)].reshape(-1, 3)
        pts = np.concatenate([pts, pts * np.array([1.0, 0.0, 1.0])])  # and the floor under it
        self.camera = self.camera.framing(pts, margin=0.8)  # framing fits a sphere: looser than the box

    def task_progress(self) -> tuple[int, int, float, float | None] | None:
        """The running task's (seed k, of n seeds, the share of all n done, seconds left or None while
        too early to tell); None when no task runs. A run that converges early makes it sooner."""
        snap = self.snap
        if snap is None or not snap.busy or snap.seed_of is None:
            return None
        k, n = snap.seed_of
        done = min(1.0, ((k - 1) + (snap.progress or 0.0)) / n)
        elapsed = time.perf_counter() - self._series_started
        left = elapsed * (1.0 - done) / done if done > 0.05 and elapsed > 0.5 else None
        return k, n, done, left

    def _follow_job(self, old, snap) -> None:
        seed_of, was = snap.seed_of, getattr(old, "seed_of", None)
        if seed_of is not None and (was is None or seed_of[0] < was[0]):
            self._series_started = time.perf_counter()
        if snap.busy and (not self._was_busy or (old is not None and old.job != snap.job)):
            self.loss = LossTrace(snap.job)
            self._job_started = time.perf_counter()
            # the motion before this job: the gesture's when the job amends its entry (a drag run again after
            # it settled), else the snapshot the UI had before it (a job may commit before the UI sees it busy,
            # as a drag's release does: its first busy snapshot already holds the edit)
            before = snap.before if snap.before is not None else \
                old.motion if old is not None and old.motion is not None else snap.motion
            if before is not None:
                self.ghost = np.asarray(before.joints)
        if snap.busy and snap.last_step is not None:
            self.loss.add(snap.last_step)
        if snap.busy:
            self.result = Result(snap.job, snap.objective_cm, snap.step, time.perf_counter() - self._job_started)
        elif self._was_busy and self.result is not None:
            # done: show what the committed entry reached (a drag's kinematic pose), not the prior's last step
            entry = self.session.current_entry
            reached = entry.info.get("objective_cm") if entry is not None else None
            if reached is not None:
                self.result = replace(self.result, objective_cm=float(reached))
        self._was_busy = snap.busy

    # --- frames -------------------------------------------------------------------------------

    @property
    def frames(self) -> int:
        motion = self.snap.shown if self.snap is not None else None
        return motion.frames if motion is not None else 0

    @property
    def frame(self) -> int:
        return min(max(int(math.floor(self.playhead + 1e-6)), 0), max(self.frames - 1, 0))

    @property
    def seconds(self) -> float:
        """The current frame's time (s) at the rig's frame rate; 0 while the session loads."""
        return self.frame / self.rig.fps if self.rig is not None else 0.0

    def set_frame(self, frame: float) -> None:
        self.playhead = float(min(max(frame, 0), max(self.frames - 1, 0)))

    def advance(self, dt: float) -> None:
        """Move the playhead by dt seconds of playback."""
        if not self.playing or self.frames < 2:
            return
        p = self.playhead + dt * self.rig.fps * self.speed
        lo, hi = self.range if self.range is not None else (0, self.frames - 1)
        if p > hi:
            if self.loop:
                p = lo + (p - hi) % max(hi - lo, 1)
            else:
                p, self.playing = hi, False
        self.playhead = p

    def edit_frames(self) -> tuple[int, int]:
        """The frames a range edit covers: the selected range, else the whole motion."""
        if self.range is not None:
            return self.range
        return 0, max(self.frames - 1, 0)

    @property
    def joints(self) -> np.ndarray | None:
        """The shown motion's joints (F, J, 3) (J = rig.joints), or None before there is one."""
        motion = self.snap.shown if self.snap is not None else None
        return None if motion is None else np.asarray(motion.joints)

    @property
    def pose(self) -> np.ndarray | None:
        j = self.joints
        return None if j is None else j[self.frame]
