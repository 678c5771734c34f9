"""`TakeDocument`: a long take edited window by window.

The take (dno.motion.take.Take) is never rewritten: the document holds it, its 20 fps t2m joints
(F20, 22, 3) in the take's own world (`source`) and the windows (dno.optim.windows) an edit has
touched. A window gets its latent the first time an edit reaches it: its stretch of the current
motion, moved to the prior's canonical placement, is imported into a `Document` of its own
(inversion + DNO fit, detail offsets for what the fit misses), which then runs the edit exactly as
a short clip's document does (streamed, coalesced, one gesture one entry). What a window's motion
changes against its fit, moved back to the world and weighted by its blend weights, is added to
`source`; frames no touched window reaches are the source's bits. Undo / redo walk the edits of
all windows in the order they were made, each undone in its own window's history.

Frame numbers in and out are the file's own (native) frames and the snapshot's motion is the take's
t2m joints at the file's rate (`shown`); the windows work at 20 fps (`grid20`, `native`). It speaks the
worker's protocol (editing.worker.Steppable) and the commands Session queues.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from dno.motion.retarget import resample, snap_fps
from dno.motion.skeleton import FPS
from dno.motion.take import Take, TakeView, take_joints
from dno.optim.windows import RAMP_FRAMES, Placement, blend, blend_weights, pick_window, window_grid
from editing.constraints import Constraint, check_weight, drag_id, find
from editing.document import Document
from editing.history import History
from editing.motion import EditConfig, EditError, Settings
from editing.snapshot import Event, Snapshot
from editing.take_frames import NativeGrid
from editing.take_project import TakeProject, WindowRecord
from editing.take_refine import TakeRefineCommands
from editing.take_window import TakeMotion, Window, native_rows

WINDOW_HISTORY_BYTES = 64 * 1024 * 1024  # undo memory of one window's document
WINDOW_FRAMES = 196  # frames of a window (at most the prior's max_frames)
WINDOW_FIT_STEPS = 0  # DNO steps of a window's fit at most: its detail offsets restore the take exactly, so the fit
# only sets the pose the prior's change starts from, which steps hardly move (4 windows, load 10: 0 steps 0.5 s, pose
# miss 11.1 cm, root path 5.0 m; 2 steps 1.3 s, 11.4 cm, 4.9 m; 5 steps 2.3 s, 10.3 cm, 1.7 m): docs/TAKES.md


class TakeDocument(TakeRefineCommands):
    """The windows of one take, their documents and the order of their edits (see the module docstring)."""

    def __init__(self, prior, take: Take, view: TakeView, publish: Callable[[Event], None],
                 settings: Callable[[], Settings], after_change: Callable[[], None] = lambda: None,
                 window_frames: int | None = None, ramp: int = RAMP_FRAMES,
                 cancelled: Callable[[int], bool] = lambda epoch: False, waiting: Callable[[], bool] = lambda: False):
        self.prior, self.take, self.view = prior, take, view
        self._publish, self._settings = publish, settings  # settings(): the session's, for a window's fit
        self._after_change = after_change  # after every edit, undo and redo (the autosave)
        self._cancelled = cancelled  # cancelled(epoch): a cancel came since `epoch` (the worker's)
        self._waiting = waiting  # waiting(): commands are queued behind the one running
        self.native_fps = snap_fps(take.fps)
        self.ratio = self.native_fps / FPS  # native frames per 20 fps frame
        self.native_source = take_joints(take, self.native_fps, view=view)  # (F, 22, 3) at the file's rate
        # (F20, 22, 3) float32, the take's world, never changed: resampled from the native joints (the
        # kinematics run once); `apply_edit` only sees its difference from the edited joints
        self.source = resample(self.native_source, self.native_fps, FPS).astype(np.float32)
        self.frames = len(self.source)
        self.native_frames = len(self.native_source)
        self.grid20 = NativeGrid(self.native_source, self.source, self.ratio)  # native frames ↔ the windows'
        self.window_frames = min(int(window_frames or WINDOW_FRAMES), int(prior.model.cfg.max_frames))
        self.grid = window_grid(self.frames, self.window_frames)
        self.ramp = min(ramp, self.window_frames // 6)  # cores (window minus ramps) overlap: any frame is in one
        self.windows: dict[int, Window] = {}
        self.active: Window | None = None
        self.motion = TakeMotion(self.source, prior.offsets)  # at 20 fps, what the windows edit
        self.shown = TakeMotion(self.native_source, prior.offsets)  # at the file's rate, what the user sees
        self.preview: TakeMotion | None = None  # at the file's rate
        self._gesture_before: TakeMotion | None = None  # shown before the open drag gesture's first commit
        # every edit so far: (its windows, its label); one window, but a refine of the take's (editing.take_refine)
        self._order: list[tuple[tuple[Window, ...], str]] = []
        self._pos = 0  # edits in effect: _order[:_pos]
        self.version = 0
        self.error: str | None = None
        self._errors: list[EditError] = []
        self._errors_lock = threading.Lock()
        self._obstacles = iter(range(1, 1 << 30))

    # --- reading ------------------------------------------------------------------------------

    def native(self, joints: np.ndarray) -> TakeMotion:
        """joints (F20, 22, 3) at 20 fps → the take's t2m joints at its own rate: the native source plus
        the change, linearly resampled, on the native frames it reaches (the others keep their bits)."""
        rows = native_rows(self.native_source, self.source, self.ratio, joints, np.arange(self.native_frames))
        return TakeMotion(rows, self.prior.offsets)

    def labels(self) -> list[str]:
        return [f"open {self.take.source}"] + [label for _, label in self._order]

    def constraints(self) -> tuple[Constraint, ...]:
        """The constraints of every window, in take frames and world coordinates."""
        out = []
        for w in self.windows.values():
            src = w.doc.active.constraints if w.doc.active is not None else w.doc.history.current.constraints
            out += [self.grid20.to_take(c, w.start, w.placement) for c in src]
        return tuple(out)

    def snapshot(self, last_step=None) -> Snapshot:
        self.version += 1
        run = self.active.doc.active if self.active is not None else None
        obj = run.run.objective if run is not None else np.inf
        progress = min(1.0, run.run.steps / max(1, run.run.problem.budget)) if run and run.kind != "edit" else None
        job = self._job  # a refine of the take: its window k of n is the run's "seed" (Snapshot.seed_of)
        seed_of = (job.total - len(job.pending), job.total) if job is not None and run is not None else None
        return Snapshot(version=self.version, motion=self.shown, preview=self.preview, last_step=last_step,
                        job=run.label if run else "", busy=run is not None, step=run.run.steps if run else 0,
                        objective_cm=float(obj) * 100.0 if np.isfinite(obj) else None, progress=progress,
                        seed_of=seed_of,
                        constraints=self.constraints(), labels=tuple(self.labels()), index=self._pos,
                        serial=self._pos, error=self.error, can_undo=self._pos > 0,
                        can_redo=self._pos < len(self._order),
                        before=self._gesture_before if run is not None and self.active.doc.amending() else None)

    def next_obstacle(self) -> int:
        return next(self._obstacles)

    def take_errors(self) -> list[EditError]:
        with self._errors_lock:
            errors, self._errors = self._errors, []
        for w in self.windows.values():
            errors += w.doc.take_errors()
        return errors

    def edited_joints(self) -> np.ndarray:
        """The committed motion's joints (F20, 22, 3) after any running edit is committed."""
        self.settled()
        return self.motion.joints

    # --- the worker's protocol ----------------------------------------------------------------

    def has_work(self) -> bool:
        return (self.active is not None and self.active.doc.has_work()) or self._job_work()

    def blocks(self) -> bool:
        return self._job is not None or (self.active is not None and self.active.doc.blocks())

    def step(self, epoch: int, cancelled: Callable[[], bool]) -> None:
        if self.active is not None and self.active.doc.has_work():
            self.active.doc.step(epoch, cancelled)
        else:
            self._job_step(epoch)

    def drop(self, epoch: int) -> None:
        if self.active is not None:
            self.active.doc.drop(epoch)
        self._job_drop(epoch)

    def fail(self, what: str | None, e: Exception) -> None:
        if what is None and self.active is not None:
            self.active.doc.fail(None, e)  # abandons the run; its error is reported by take_errors
            return
        err = e if isinstance(e, EditError) else EditError(f"internal error in {what}: {type(e).__name__}: {e}")
        with self._errors_lock:
            self._errors.append(err)
        self.error = str(err)
        self._publish(Event("error", self.snapshot(), self.error))

    # --- windows ------------------------------------------------------------------------------

    def _compose(self, lo: int = 0, hi: int | None = None, override: tuple[Window, np.ndarray] | None = None
                 ) -> np.ndarray:
        """20 fps frames [lo, hi) (default all), (hi - lo, 22, 3): source plus the weighted change of each window
        reaching them (window w as joints `override` if given), added in the whole take's order: its values."""
        hi = self.frames if hi is None else hi
        layers = []
        for w in self.windows.values():
            a, b = max(lo, w.start), min(hi, w.stop)
            if a < b:
                joints = override[1] if override is not None and override[0] is w else w.doc.motion.joints
                part = slice(a - w.start, b - w.start)
                layers.append((a - lo, w.weights[part], w.delta(joints)[part]))
        return blend(self.source[lo:hi], layers)

    def _with_window(self, w: Window, joints: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(20 fps joints (F20, 22, 3), shown joints (N, 22, 3)) of the take with window w's frames composed
        anew (its motion, or `joints`): only the frames w reaches are computed, the rest are copied."""
        motion, shown = np.array(self.motion.joints), np.array(self.shown.joints)
        motion[w.start:w.stop] = self._compose(w.start, w.stop, None if joints is None else (w, joints))
        rows = np.arange(max(0, int(np.floor((w.start - 1) * self.ratio))),  # the native frames between w's 20 fps
                         min(self.native_frames, int(np.ceil(w.stop * self.ratio)) + 1))  # ones (one more each side)
        shown[rows] = native_rows(self.native_source, self.source, self.ratio, motion, rows)
        return motion, shown

    def _on_window(self, w: Window, event: Event) -> None:
        """A window document's event → the take's: its motion composed into the take."""
        if w.fitted is None:  # the window's own fit: show its progress, not its motion
            self._publish(Event(event.kind, self.snapshot(event.snapshot.last_step), event.message))
            return
        if event.kind == "step" and event.snapshot.preview is not None:
            self.preview = TakeMotion(self._with_window(w, event.snapshot.preview.joints)[1], self.prior.offsets)
        elif event.kind in ("commit", "restore", "cancel"):
            motion, shown = self._with_window(w)
            self.preview = None
            index = w.doc.history.index
            if event.kind == "commit" and index > w.index_seen and w.doc.gesture is not None:
                self._gesture_before = self.shown  # a gesture's first commit: what its later runs change
            self.motion, self.shown = TakeMotion(motion, self.prior.offsets), TakeMotion(shown, self.prior.offsets)
            if event.kind == "commit" and index > w.index_seen:
                joins = self._joins(w)  # a take's refine: its windows after the first join its entry
                label = self._job_commit(w) or event.message
                if joins:
                    self._order[self._pos - 1] = (self._order[self._pos - 1][0] + (w,), label)
                else:
                    del self._order[self._pos:]
                    self._order.append(((w,), label))
                    self._pos += 1
            elif event.kind == "commit" and self._pos > 0 and self._order[self._pos - 1][0] == (w,):
                self._order[self._pos - 1] = ((w,), event.message)  # a gesture's commit replaced its last
            w.index_seen = index
        if event.kind == "error":
            self.error = event.message
        elif event.kind == "commit":
            self.error = None
        self._publish(Event(event.kind, self.snapshot(event.snapshot.last_step), event.message))
        if event.kind in ("commit", "restore"):
            self._after_change()

    def window(self, epoch: int, frames: list[int], settings: Settings) -> Window | None:
        """The window an edit of take frames `frames` goes to, fitted (on first touch) and made active;
        None when a cancel interrupted its fit (the edit is dropped, as a cancel drops queued commands)."""
        if not frames:
            raise EditError("the edit reaches no frame of the take; place it over the motion")
        try:
            k = pick_window(self.grid, frames, self.frames, self.ramp, fitted=self.windows)
        except ValueError as e:
            raise EditError(str(e)) from None
        self._switch(self.windows.get(k))
        if k not in self.windows and (fitted := self._fit(epoch, k, settings)) is not None:
            self.windows[k] = fitted
        self.active = self.windows.get(k)
        return self.active

    def _switch(self, w: Window | None) -> None:
        """Commit the running edit of another window before `w` takes a command."""
        if self.active is not None and self.active is not w:
            self.active.doc.settled()
            self.active = None

    def _new_window(self, k: int, placement: Placement) -> Window:
        start, stop = self.grid[k]
        w = Window(k, start, stop, blend_weights((start, stop), self.frames, self.ramp), placement)
        w.doc = Document(self.prior, History(WINDOW_HISTORY_BYTES), lambda ev: self._on_window(w, ev), lambda: None)
        return w

    def _fit(self, epoch: int, k: int, settings: Settings) -> Window | None:
        """Window k fitted to the current motion, or None when a cancel came before a fit step (nothing kept)."""
        start, stop = self.grid[k]
        current = self.motion.joints[start:stop]
        placement = Placement.canonical(current)
        w = self._new_window(k, placement)
        self.active = w
        goal = placement.to_local(current).astype(np.float32)
        settings = settings.with_edit(fit_steps=min(settings.edit.fit_steps, WINDOW_FIT_STEPS))
        try:
            w.doc.import_joints(epoch, goal, f"fit frames {start}-{stop - 1}", settings)
            while w.doc.has_work() and not self._cancelled(epoch):
                w.doc.step(epoch, lambda: self._cancelled(epoch))
        finally:
            self.active = None
        if self._cancelled(epoch):
            self._publish(Event("cancel", self.snapshot(), f"cancelled fit frames {start}-{stop - 1}"))
            return None
        errors = w.doc.take_errors()
        if errors or w.doc.motion is None:
            raise EditError(f"frames {start}-{stop - 1} of the take could not be fitted: "
                            f"{errors[0] if errors else 'no motion'}")
        w.fitted = np.asarray(w.doc.motion.joints, np.float64)
        w.index_seen = w.doc.history.index
        return w

    def _local(self, w: Window, c: Constraint) -> Constraint:
        """A constraint in take (native) frames and world coordinates → window frames and placement (take_frames)."""
        return self.grid20.to_window(c, w.start, w.placement)

    def _owner(self, cid: str) -> Window:
        for w in self.windows.values():
            try:
                find(w.doc._pending()[1], cid)
                return w
            except EditError:
                continue
        names = ", ".join(c.id for c in self.constraints()) or "none"
        raise EditError(f"no constraint {cid!r}; the active ones are: {names}")

    # --- commands -----------------------------------------------------------------------------

    def upsert(self, epoch: int, key: str, label: str, source, run: bool, edit: EditConfig) -> None:
        """Add or change constraint `key` (in take frames and world coordinates) in the window it reaches."""
        a = self.active
        # an update of the active window's running drag, or of the gesture open there (grabbed, or committed once
        # and moved again), stays in it: one gesture, one entry
        if a is not None and not ((a.doc.active is not None and a.doc.active.key == key) or a.doc.gesture == key):
            self._switch(None)
        c = source(self.shown, self.constraints()) if callable(source) else source
        c.terms(self.native_frames)  # validates before anything changes
        w = self.window(epoch, self.grid20.edited20(c, self.shown.joints), replace(self._settings(), edit=edit))
        if w is not None:
            w.doc.upsert(epoch, key, label, self._local(w, c), run, edit)

    def grab(self, epoch: int, joint: int, frame: int, hold: tuple[int, int] | None, edit: EditConfig) -> None:
        """Mouse-down: fit the window under native `frame` now if it has no latent yet, and open the gesture, its
        Jacobian prepared unless the drag is waiting already (its run computes one; a release needs none)."""
        native, (lo, hi) = frame, self.grid20.span(*(hold or (frame, frame)))  # as the drag's window constraint
        w = self.window(epoch, list(range(lo, hi + 1)), replace(self._settings(), edit=edit))
        if w is not None:
            ahead = replace(edit, solver="dno") if self._waiting() else edit  # "dno": no Jacobian to prepare
            w.doc.grab(epoch, joint, min(max(self.grid20.to20(native), lo), hi) - w.start, (lo - w.start, hi - w.start),
                       ahead)
            if w.doc.gesture is not None:  # the gesture is the session's drag id, in the file's frames
                w.doc.gesture = drag_id(joint, native)

    def release(self, epoch: int, key: str) -> None:
        """Mouse-up of drag `key`: the active window's drag commits what is shown (editing.release)."""
        if self.active is not None:
            self.active.doc.release(epoch, key)

    def hurry(self, key: str) -> None:
        """Any thread, as a release of `key` is queued: the active window's drag step in flight stops."""
        if (w := self.active) is not None:
            w.doc.hurry(key)

    def remove(self, epoch: int, cid: str) -> None:
        w = self._owner(cid)
        self._switch(w)
        self.active = w
        w.doc.remove(epoch, cid)

    def set_enabled(self, epoch: int, cid: str, enabled: bool | None, edit: EditConfig) -> None:
        w = self._owner(cid)
        self._switch(w)
        self.active = w
        w.doc.set_enabled(epoch, cid, enabled, edit)

    def set_weight(self, epoch: int, cid: str, weight: float, edit: EditConfig) -> None:
        check_weight(weight)
        w = self._owner(cid)
        self._switch(w)
        self.active = w
        w.doc.set_weight(epoch, cid, weight, edit)

    def undo(self, epoch: int) -> None:
        self._switch(None)
        if self._pos == 0:
            return
        windows = self._order[self._pos - 1][0]
        self._pos -= 1
        for w in reversed(windows):
            w.doc.undo(epoch)

    def redo(self, epoch: int) -> None:
        self._switch(None)
        if self._pos == len(self._order):
            return
        windows = self._order[self._pos][0]
        self._pos += 1
        for w in windows:
            w.doc.redo(epoch)

    def settled(self) -> None:
        """Commit a running edit (before saving and exporting)."""
        self._switch(None)

    def current_motion(self) -> TakeMotion:
        """The committed motion at 20 fps (the t2m export's)."""
        self.settled()
        return self.motion

    # --- projects -----------------------------------------------------------------------------

    def project_state(self, take_path: Path, take_hash: str, prior_id: str, meta: dict,
                      settle: bool = True) -> TakeProject:
        """What a take project stores (worker thread: the histories are not changing meanwhile); settle:
        commit a running edit first (a save; an autosave after a commit has none to commit)."""
        if settle:
            self.settled()
        windows = [WindowRecord(w.index, w.start, w.stop, w.placement.phi, w.placement.origin, w.fitted,
                                list(w.doc.history.entries), w.doc.history.index) for w in self.windows.values()]
        return TakeProject(take_path, take_hash, dict(self.view.joint_map), windows,
                           [(tuple(w.index for w in ws), label) for ws, label in self._order], self._pos, prior_id,
                           meta)

    def restore(self, project: TakeProject) -> None:
        """Replace the windows and edits with a project's (the take must be the project's)."""
        self.settled()
        windows = {}
        for r in project.windows:
            if self.grid[r.index] != (r.start, r.stop):
                raise EditError(f"the project's window {r.index} is frames {r.start}-{r.stop - 1}, this prior's "
                                f"is {self.grid[r.index]}; open the project with the prior it was made with")
            w = self._new_window(r.index, Placement(r.phi, r.origin))
            w.fitted = np.asarray(r.fitted, np.float64)
            w.doc.replace_history(r.entries, r.history_index)
            w.index_seen = r.history_index
            windows[r.index] = w
        self.windows, self.active = windows, None
        self._order = [(tuple(windows[k] for k in ks), label) for ks, label in project.order]
        self._pos = project.pos
        self.motion, self.preview = TakeMotion(self._compose(), self.prior.offsets), None
        self.shown = self.native(self.motion.joints)
        self._publish(Event("restore", self.snapshot(), "opened project"))

    def __getattr__(self, name: str):
        if name in ("generate", "inbetween", "blend", "complete", "import_joints", "load_latent",
                    "choose", "replace_history"):
            def refuse(*args, **kw):
                raise EditError(f"{name} works on clips of at most {self.prior.model.cfg.max_frames} frames, not on "
                                f"a long take; open a clip (or Session.import_motion a part of the take) for it")
            return refuse
        raise AttributeError(name)
