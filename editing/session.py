"""`Session`: what the GUI, the console and scripts talk to; it checks arguments, queues commands on
its worker and publishes the document's state.

    s = Session.open("walk.bvh")                       # import: inversion + DNO fit, streamed
    s.drag("right_wrist", frame=40, to=(0.3, 1.6, 0.2))
    s.wait()                                           # scripts wait; the GUI polls s.snapshot()
    s.undo()
    s.export_bvh("out.bvh")

Every method returns at once: work goes to one worker thread through a command queue and runs
in order on the `editing.document.Document`. Read the state with `snapshot()` (an immutable
`Snapshot`, cheap, any thread) or `add_listener(fn)` (fn(Event) on the worker thread: keep it
short). Arguments are checked on the caller's thread where they can be (an `EditError` is raised
then and nothing is queued); what can only be checked when a command runs is reported by an
"error" event, in `snapshot().error`, and raised by the next `wait()`. A refused command leaves the
session unchanged.
"""

from __future__ import annotations

import itertools
import logging
import threading
import weakref
from collections.abc import Callable, Sequence
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from editing import constraints as cons
from editing import drags, files, take_frames
from editing.constraints import find
from editing.document import Builder, Document
from editing.history import DEFAULT_LIMIT_BYTES, History
from editing.motion import EditConfig, EditError, Motion, Settings, joint_index
from editing.project import ProjectStore
from editing.rig import Rig, rig_of
from editing.session_files import FileCommands
from editing.session_tasks import TaskCommands
from editing.snapshot import Event, Snapshot
from editing.take_project import file_hash, is_take_project
from editing.take_session import TakeCommands
from editing.worker import Command, Gate, Worker

log = logging.getLogger(__name__)
Listener = Callable[[Event], None]
DECODING_FIELDS = ("ddim_steps", "content", "style", "guidance", "student")  # the Settings fields `configure` changes
EDIT_FIELDS = tuple(f.name for f in fields(EditConfig))


class Session(TakeCommands, TaskCommands, FileCommands):
    """An editing session on one prior. prior: a `dno.prior.prior.Prior` or a path (default assets/prior.pt).

    autosave: True (beside the project, or in editing.autosave.autosave_dir() while untitled), a
    path, or False. threads: torch threads of the worker (default 1: it leaves the other core to the
    GUI thread; None: torch's default). gate: a test hook (editing.worker.Gate) that makes the
    worker's progress step-by-step controllable. A session is a context manager (`with Session() as s:`
    closes it); `Session.live()` lists the sessions not yet closed (editing.script waits for them).
    """

    _live: weakref.WeakSet[Session] = weakref.WeakSet()  # every session of this process not yet closed

    def __init__(self, prior=None, *, settings: Settings | None = None, autosave: bool | str | Path = True,
                 history_bytes: int = DEFAULT_LIMIT_BYTES, threads: int | None = 1, gate: Gate | None = None,
                 take: tuple | None = None):
        from dno.prior.prior import Prior, load_prior

        self.prior = prior if isinstance(prior, Prior) else load_prior(prior)
        self._settings = settings or Settings()
        self._snap = Snapshot()
        self._lock = threading.Lock()
        self._stamps = itertools.count(1)  # snapshot versions: the worker's and the drag previews' (_show_drag)
        self._dragging: cons.Constraint | None = None  # the newest drag target, shown kinematically until done
        self._listeners: list[Listener] = []
        self._rig: Rig | None = None
        self.history = History(history_bytes)
        self._store = ProjectStore(self.prior, self.history, autosave)
        self._take = take  # (Take, TakeView) of a long take (Session.open), edited window by window
        self._doc = Document(self.prior, self.history, self._publish, self._store.autosave) if take is None \
            else self._take_document(take)
        if take is not None:
            self._publish(Event("restore", self._doc.snapshot(), f"opened {take[0].source}"))
        self._worker = Worker(self._doc, gate, threads)
        self.gate = gate
        Session._live.add(self)

    @classmethod
    def live(cls) -> list[Session]:
        """The sessions of this process that are not closed yet."""
        return list(cls._live)

    # --- opening ------------------------------------------------------------------------------

    @classmethod
    def open(cls, path: str | Path, prior=None, *, allow_other_prior: bool = False, joint_map=None,
             as_take: bool = False, **kw) -> Session:
        """A session on a project (.dno), an imported clip (.bvh, .bvh.gz, .npy; imported whole), or a take:
        an ASF/AMC take, a BVH longer than the prior's window (`rig.max_frames` at 20 fps), or any BVH
        with `as_take` or a `joint_map` (a dict or JSON path, dno.motion.joint_map). A take is read
        here (ready to edit when this returns: no fit up front) and edited window by window
        (editing.take_document); it exports onto its own rig. Clips and projects return at once."""
        from dno.prior.prior import Prior, load_prior

        path = Path(path)
        prior = prior if isinstance(prior, Prior) else load_prior(prior)
        if is_take_project(path):
            return cls._take_project(path, prior, allow_other_prior, path, **kw)
        take = files.open_take(path, int(prior.model.cfg.max_frames), joint_map, as_take)
        if take is not None:
            s = cls(prior, take=take, **kw)
            s._store.take_file = (path.resolve(), file_hash(path))
            return s
        s = cls(prior, **kw)
        if files.suffix(path) == ".dno":
            s.open_project(path, allow_other_prior)
        else:
            s.import_motion(path)
        return s

    @classmethod
    def recover(cls, path: str | Path, prior=None, **kw) -> Session:
        """A session on the history of the autosave `path` a crashed session left (see
        editing.find_recoverable); a clean close of this session removes that file."""
        path = Path(path)
        if is_take_project(path):
            s = cls._take_project(path, prior, False, None, **kw)
            s._store.recovery_project(path)
            return s
        s = cls(prior, **kw)
        project = s._store.recovery_project(path)
        s._submit("io", "recover", lambda e: s._store.load(s._doc, path, False, project))
        return s

    def open_project(self, path: str | Path, allow_other_prior: bool = False) -> None:
        """Replace this session's history with a project file's (queued)."""
        path = Path(path)
        self._submit("io", f"open {path.name}", lambda e: self._open_project_file(e, path, allow_other_prior))

    @property
    def rig(self) -> Rig:
        """The skeleton, frame rate, window length and label names this session edits with."""
        if self._rig is None:  # a take plays and numbers its frames at the file's own rate
            rig = rig_of(self.prior)
            self._rig = rig if not self.is_take else replace(rig, fps=self._doc.native_fps)
        return self._rig

    @property
    def prior_id(self) -> str:
        return self._store.prior_id

    @property
    def project(self) -> Path | None:
        """The project file this session saves to (None: untitled)."""
        return self._store.project

    @property
    def settings(self) -> Settings:
        """The settings of commands issued from now on; change them with `configure`."""
        return self._settings

    # --- reading the state --------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        """The newest published state (immutable; never blocks on torch)."""
        with self._lock:
            return self._snap

    @property
    def motion(self) -> Motion | None:
        """The committed current motion."""
        return self.snapshot().motion

    @property
    def shown(self) -> Motion | None:
        """What to draw now: the streamed preview during a run, else the committed motion."""
        return self.snapshot().shown

    @property
    def busy(self) -> bool:
        return not self._worker.idle()

    def add_listener(self, fn: Listener) -> Callable[[], None]:
        """Call fn(Event) on the worker thread after every step, commit, undo/redo, cancel and error;
        returns a function that removes it."""
        with self._lock:
            self._listeners.append(fn)

        def remove() -> None:
            with self._lock:
                if fn in self._listeners:
                    self._listeners.remove(fn)

        return remove

    # --- constraint edits ---------------------------------------------------------------------

    def drag(self, joint: str | int, frame: int, to: Sequence[float], hold: tuple[int, int] | None = None) -> str:
        """Move `joint` at `frame` to `to` (x, y, z) metres, over the frames of `hold` = (first, last) if
        given. Dragging the same joint at the same frame again follows the new target in the running
        optimisation. Returns the constraint id."""
        j = joint_index(joint)
        frames = self._frames_now()
        cons.check_frame(frame, frames)
        if hold is not None:
            cons.check_frame(hold[0], frames, "hold start")
            cons.check_frame(hold[1], frames, "hold end")
        c = cons.drag(j, frame, tuple(float(v) for v in to), hold)
        self._edit(c.id, f"drag {c.label.split(' ', 1)[1]}", c, True)
        self._show_drag(c)
        return c.id

    def _show_drag(self, c: cons.Constraint) -> None:
        """Show the drag's kinematic pose at once, on the caller's thread (numpy, a few ms), so the joint is
        at the target before the worker's next step; the worker's snapshots then carry the newest target."""
        with self._lock:
            self._dragging = c
            self._snap = self._with_drag(self._snap)

    def _with_drag(self, snap: Snapshot) -> Snapshot:
        """snap with the newest drag's pose as its preview (lock held; as it is without one): the run's
        newest result with the limb at the newest target, which is what a release commits."""
        c, edit = self._dragging, self._settings.edit
        shown = take_frames.shown_drag(snap.motion, snap.preview, c, edit, self.rig, snap.constraints) \
            if self.is_take else drags.shown_drag(snap.motion, snap.result, c, edit, snap.constraints)
        # a take: until its window's run shows its own
        return replace(snap, preview=shown or snap.preview, version=next(self._stamps))

    def release(self, joint: str | int, frame: int) -> None:
        """Mouse-up after dragging `joint` at `frame`: a kinematic drag commits the pose shown for its final
        target at once (editing.release), its step in flight abandoned; not `settle_s` later (a take's
        drag: in the window it runs in)."""
        j = joint_index(joint)
        cid = cons.drag_id(j, int(frame))
        self._submit("edit", f"release {cons.JOINT_NAMES[j]}", lambda e: self._doc.release(e, cid), key=cid)
        self._doc.hurry(cid)

    def grab(self, joint: str | int, frame: int, hold: tuple[int, int] | None = None) -> None:
        """Mouse-down on a handle: the drags of `joint` at `frame` that follow are one gesture (they commit
        as one history entry, until any other command), and the worker prepares the optimisation so
        the first drag update comes sooner. Changes nothing else."""
        j = joint_index(joint)
        cons.check_frame(frame, self._frames_now())
        edit = self._settings.edit
        self._submit("grab", f"grab {cons.JOINT_NAMES[j]}", lambda e: self._doc.grab(e, j, frame, hold, edit))

    def pin(self, joint: str | int, frames: int | tuple[int, int]) -> str:
        """Keep `joint` where it is now over a frame or (first, last) range during later edits."""
        j = joint_index(joint)
        first, last = (frames, frames) if isinstance(frames, (int, np.integer)) else frames
        for f in (first, last):
            cons.check_frame(f, self._frames_now())
        if last < first:
            raise EditError(f"pin range ({first}, {last}) ends before it starts")
        cid = f"pin:{cons.JOINT_NAMES[j]}@{first}-{last}"
        self._edit(cid, f"pin {cons.JOINT_NAMES[j]}", lambda m, cs: cons.pin(j, (first, last), m.joints), False)
        return cid

    def set_root_path(self, frames: Sequence[int], points: Sequence[Sequence[float]]) -> str:
        """The pelvis at ground points (x, z), one per frame (replaces the previous root path)."""
        for f in frames:
            cons.check_frame(f, self._frames_now())
        c = cons.root_path(list(frames), [tuple(p) for p in points])
        self._edit(c.id, "root path", c, True)
        return c.id

    def add_obstacle(self, center: Sequence[float], radius: float) -> str:
        """A circle on the ground (center (x, z), radius m) the pelvis keeps out of. Returns its id."""
        c = cons.obstacle(self._doc.next_obstacle(), tuple(center), radius)
        self._edit(c.id, "add obstacle", c, True)
        return c.id

    def move_obstacle(self, cid: str, center: Sequence[float], radius: float | None = None) -> None:
        """Move (and optionally resize) obstacle `cid`; a stream of moves coalesces like a drag."""
        if not cid.startswith("obstacle:") or not cid[9:].isdigit():
            raise EditError(f"{cid!r} is not an obstacle id; use the id add_obstacle returned")
        cons.obstacle(0, tuple(center), 1.0 if radius is None else radius)  # check the arguments now

        def build(m: Motion, current: tuple[cons.Constraint, ...]) -> cons.Constraint:
            old = find(current, cid)
            return cons.obstacle(int(cid[9:]), tuple(center), old.get("radius") if radius is None else radius)

        self._edit(cid, "move obstacle", build, True)

    def set_keyframe(self, frame: int, pose: np.ndarray | None = None) -> str:
        """The whole pose (22, 3) at `frame`; without a pose, lock the pose it has now."""
        cons.check_frame(frame, self._frames_now())
        if pose is None:
            cid = f"key@{frame}"
            self._edit(cid, f"keyframe {frame}", lambda m, cs: cons.keyframe(frame, m.joints[frame]), False)
            return cid
        c = cons.keyframe(frame, np.asarray(pose))
        self._edit(c.id, f"keyframe {frame}", c, True)
        return c.id

    def remove_constraint(self, cid: str) -> None:
        self._submit("commit", f"remove {cid}", lambda e: self._doc.remove(e, cid))

    def toggle_constraint(self, cid: str, enabled: bool | None = None) -> None:
        """Flip (or set) a constraint; turning one on optimises for it."""
        edit = self._settings.edit
        self._submit("edit", f"toggle {cid}", lambda e: self._doc.set_enabled(e, cid, enabled, edit), key=cid)

    def set_weight(self, cid: str, weight: float) -> None:
        """Weigh constraint `cid` against the others and against content preservation (default 1; in
        (0, 100]); an enabled constraint is optimised for again. Gauss-Newton steps meet point
        constraints exactly where they can, so the weight matters where constraints compete."""
        cons.check_weight(weight)
        edit = self._settings.edit
        self._submit("edit", f"weight {cid}", lambda e: self._doc.set_weight(e, cid, weight, edit), key=cid)

    def _edit(self, key: str, label: str, source: cons.Constraint | Builder, run: bool) -> None:
        edit = self._settings.edit
        self._submit("edit", label, lambda e: self._doc.upsert(e, key, label, source, run, edit), key=key)

    # --- history, control ---------------------------------------------------------------------

    def undo(self) -> None:
        self._submit("undo", "undo", self._doc.undo)

    def redo(self) -> None:
        self._submit("redo", "redo", self._doc.redo)

    def cancel(self) -> int:
        """Abandon the running optimisation and every queued command; the state stays as committed.
        Returns the number of queued commands dropped."""
        return self._worker.cancel()

    def configure(self, **changes) -> None:
        """Change settings of the commands issued from now on: EditConfig fields (lr, max_steps, tol_cm,
        ...) and the decoding fields ddim_steps, content, style, guidance, student (when the prior has one)."""
        unknown = sorted(set(changes) - set(DECODING_FIELDS) - set(EDIT_FIELDS))
        if unknown:
            raise EditError(f"unknown setting {', '.join(unknown)}; configure takes {', '.join(DECODING_FIELDS)} "
                            f"and the EditConfig fields {', '.join(EDIT_FIELDS)}")
        top = {k: v for k, v in changes.items() if k in DECODING_FIELDS}
        if top.get("student") and not self.rig.student:
            raise EditError("this prior carries no one-call student; load a prior file written by "
                            "`python -m dno.prior.distill --export`, or attach one (dno.prior.distill.attach_student)")
        edit = {k: v for k, v in changes.items() if k not in DECODING_FIELDS}
        self._settings = replace(self._settings, **top).with_edit(**edit)

    def wait(self, timeout: float | None = None) -> None:
        """Block until every queued command has run and the autosave is written; raise the first
        EditError of those commands (TimeoutError if not idle within `timeout` s)."""
        if not self._worker.wait(timeout):
            raise TimeoutError(f"the session is still busy after {timeout} s; call wait() again or cancel()")
        self._store.flush(timeout)
        errors = self._doc.take_errors()
        if errors:
            more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
            raise EditError(f"{errors[0]}{more}") from errors[0]

    @property
    def autosave_file(self) -> Path | None:
        """Where this session autosaves (None before its first commit, or with autosave off)."""
        return self._store.autosave_file

    def close(self, keep_autosave: bool = False) -> None:
        """Stop the worker (cancelling what runs) and remove the autosave: a clean close."""
        Session._live.discard(self)
        self._worker.close()
        self._store.close(keep_autosave)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- plumbing -----------------------------------------------------------------------------

    def _frames_now(self) -> int | None:
        """The motion length to check frames against now (None while queued work may change it)."""
        snap = self.snapshot()
        return snap.motion.frames if snap.motion is not None and self._worker.idle() else None

    def _reader(self, path: str | Path, start: int = 0, frames: int | None = None,
                skeleton: str | None = None) -> Callable[[], np.ndarray]:
        """Reading joints (F, 22, 3) from a motion file, done when the command runs."""
        return lambda: files.read_motion(path, self.prior.offsets, self.prior.model.cfg.max_frames, start, frames,
                                         skeleton)

    def _submit(self, kind: str, label: str, execute: Callable[[int], None], key: str | None = None) -> None:
        if self._dragging is not None and key != self._dragging.id:
            self._dragging = None  # any other command ends the drag's kinematic preview
        self._worker.submit(Command(kind, label, execute, key))

    def _publish(self, event: Event) -> None:
        with self._lock:
            if event.kind not in ("step", "commit"):  # an undo, cancel or error: the drag is over
                self._dragging = None
            self._snap = self._with_drag(event.snapshot)
            event = replace(event, snapshot=self._snap)
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(event)
            except Exception:  # noqa: BLE001 — a listener's bug must not stop the worker
                log.exception("session listener %r failed on a %s event", fn, event.kind)
