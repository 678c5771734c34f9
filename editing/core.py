"""The document as the worker thread sees it: history, the current motion, the active DNO run.

Every method here runs on the session's worker thread (editing.worker), which is the only writer;
callers see the state through immutable `Snapshot`s published after every change. Semantics:
- an edit changes the constraint set and starts a run from the current latent; an edit of the same
  constraint id while it runs retargets that run (coalescing), any other command first commits it
  (superseding), so every edit still becomes exactly one history entry;
- whole-motion tasks and imports run to the end before the next command is taken;
- a run cancelled (epoch bumped) is dropped without a trace: the state is what it was before it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dno.optim.optimize import StepInfo
from editing.constraints import Constraint
from editing.engine import Problem, Run, decode_motion, with_detail
from editing.history import Entry, History, latent_array
from editing.motion import EditError, Motion, Settings


@dataclass(frozen=True, eq=False)
class Snapshot:
    """What a caller may read at any moment. `motion` is the committed current motion; `preview` the
    newest motion streamed by a running optimisation (None when none runs); `shown` the one to draw."""

    version: int = 0
    motion: Motion | None = None
    preview: Motion | None = None
    info: StepInfo | None = None  # the newest DNO step of the active run
    job: str = ""  # label of the running job, "" when idle
    busy: bool = False
    step: int = 0
    objective_cm: float | None = None
    progress: float | None = None  # fraction of the step budget used, for tasks and imports
    constraints: tuple[Constraint, ...] = ()
    labels: tuple[str, ...] = ()
    index: int = -1
    serial: int = -1  # serial of the current entry
    error: str | None = None  # the last refused command's message (until the next commit)

    @property
    def shown(self) -> Motion | None:
        return self.preview if self.preview is not None else self.motion

    @property
    def can_undo(self) -> bool:
        return self.index > 0

    @property
    def can_redo(self) -> bool:
        return 0 <= self.index < len(self.labels) - 1


@dataclass(frozen=True, eq=False)
class Event:
    """Sent to listeners (on the worker thread): kind is "step" | "commit" | "cancel" | "error" |
    "restore" | "saved"."""

    kind: str
    snapshot: Snapshot
    message: str = ""


@dataclass(eq=False)
class Active:
    """The running optimisation and the entry it will commit."""

    run: Run
    kind: str  # "edit" | "task" | "import"
    key: str | None
    label: str
    constraints: tuple[Constraint, ...]
    settings: Settings
    seed: int
    epoch: int
    start: Motion  # the motion the run started from (content reference of edits)
    start_z: np.ndarray
    info: dict = field(default_factory=dict)
    preview: Motion | None = None
    started: float = field(default_factory=time.perf_counter)
    goal: np.ndarray | None = None  # an import's joints (F, 22, 3): what the fit's detail offsets restore


class Core:
    """Worker-side state and the operations commands perform on it."""

    def __init__(self, prior, history: History, publish: Callable[[Event], None], epoch: Callable[[], int],
                 after_commit: Callable[[], None], report: Callable[[EditError], None]):
        self.prior, self.history = prior, history
        self._publish, self._epoch, self._after_commit, self._report = publish, epoch, after_commit, report
        self.motion: Motion | None = None
        self.active: Active | None = None
        self.prefetched = None  # an editing.engine.Prefetch from the last grab
        self.gesture: str | None = None  # the constraint id of the open drag gesture (Session.grab)
        self._gesture_serials: set[int] = set()  # entries that gesture committed
        self.serial = 0
        self.version = 0
        self.error: str | None = None

    # --- reading ------------------------------------------------------------------------------

    @property
    def current(self) -> Entry:
        entry = self.history.current
        if entry is None or self.motion is None:
            raise EditError("there is no motion yet: open a file, or generate one first")
        return entry

    def working(self) -> tuple[Motion, np.ndarray, tuple[Constraint, ...], Settings]:
        """(motion, z, constraints, settings) an edit builds on: the committed state."""
        entry = self.current
        return self.motion, entry.z, entry.constraints, entry.settings

    def snapshot(self, info: StepInfo | None = None, preview: Motion | None = None) -> Snapshot:
        self.version += 1
        a, entry = self.active, self.history.current
        progress = None
        if a is not None and a.kind != "edit":
            progress = min(1.0, a.run.steps / max(1, a.run.problem.budget))
        obj = a.run.objective if a is not None else np.inf
        return Snapshot(self.version, self.motion, preview, info, a.label if a else "", a is not None,
                        a.run.steps if a else 0, None if not np.isfinite(obj) else obj * 100.0, progress,
                        a.constraints if a else (entry.constraints if entry else ()), tuple(self.history.labels()),
                        self.history.index, entry.serial if entry else -1, self.error)

    # --- worker hooks -------------------------------------------------------------------------

    def has_run(self) -> bool:
        return self.active is not None

    def blocks(self) -> bool:
        return self.active is not None and self.active.kind != "edit"

    def drop_run(self, epoch: int) -> None:
        """Abandon the active run if it was started before a cancel (epoch changed)."""
        if self.active is not None and self.active.epoch != epoch:
            label = self.active.label
            self.active = None
            self._publish(Event("cancel", self.snapshot(), f"cancelled {label}"))

    def step(self, epoch: int) -> None:
        a = self.active
        info = a.run.step()
        if not info.reverted:  # a reverted (non-finite) step keeps showing the last finite motion
            a.preview = Motion(info.joints[0], self.prior.denormalize(info.x[0]).numpy())
        self._publish(Event("step", self.snapshot(info, a.preview)))
        if a.run.reason and self._epoch() == epoch:
            self.finish(a.run.reason)

    def fail(self, message: str) -> None:
        self.error = message
        self._publish(Event("error", self.snapshot(), message))

    # --- committing ---------------------------------------------------------------------------

    def commit(self, z: np.ndarray, constraints: tuple[Constraint, ...], settings: Settings, label: str,
               seed: int = 0, info: dict | None = None, key: str | None = None) -> Entry:
        """Decode z, push a new entry (dropping the redo branch) and publish it. A commit of the open
        gesture's constraint replaces that gesture's previous entry: one drag, one undo step."""
        motion = decode_motion(self.prior, z, settings)
        self.serial += 1
        entry = Entry(z, constraints, settings, label, seed, dict(info or {}), self.serial)
        current = self.history.current
        if key is not None and key == self.gesture and current is not None and current.serial in self._gesture_serials:
            self.history.replace_current(entry)
        else:
            self.history.push(entry)
        if key is not None and key == self.gesture:
            self._gesture_serials.add(entry.serial)
        self.motion, self.error = motion, None
        self._publish(Event("commit", self.snapshot(), label))
        self._after_commit()
        return entry

    def finish(self, reason: str) -> None:
        """Commit the active run's newest shown latent as one entry."""
        a, self.active = self.active, None
        if a.run.last is None and a.run.steps > 0 and reason != "superseded":
            raise EditError(f"{a.label}: every optimisation step gave a non-finite motion, so nothing was "
                            f"changed; move the target closer or undo the last edits")
        info = {**a.info, "reason": reason, "steps": a.run.steps, "seconds": round(time.perf_counter() - a.started, 4)}
        if np.isfinite(a.run.objective):
            info["objective_cm"] = round(a.run.objective * 100.0, 4)
        key = a.key if a.kind == "edit" else None
        settings = a.settings
        if a.goal is not None and settings.edit.keep_detail:
            settings = with_detail(self.prior, a.run.shown_z, settings, a.goal)
            info["fit_cm"] = round(float(np.linalg.norm(settings.detail.offsets, axis=-1).mean()) * 100.0, 4)
        self.commit(a.run.shown_z, a.constraints, settings, a.label, a.seed, info, key)

    def open_gesture(self, key: str | None) -> None:
        """Start (key) or end (None) a drag gesture whose commits make one history entry."""
        self.gesture, self._gesture_serials = key, set()

    def settle(self) -> None:
        """Before a command other than a coalescing update: commit a running edit (superseded)."""
        if self.active is not None:
            try:
                self.finish("superseded")
            except EditError as e:  # the superseded edit failed; the new command still runs
                self._report(e)

    def start(self, kind: str, key: str | None, label: str, z0: np.ndarray, problem: Problem,
              constraints: tuple[Constraint, ...], settings: Settings, seed: int, epoch: int,
              start: Motion | None = None, info: dict | None = None, goal: np.ndarray | None = None) -> None:
        z0 = latent_array(z0)
        start = start if start is not None else decode_motion(self.prior, z0, settings)
        run = Run(self.prior, settings, z0, problem)
        self.active = Active(run, kind, key, label, constraints, settings, seed, epoch, start, z0, dict(info or {}),
                             start, goal=goal)
        self._publish(Event("step", self.snapshot(preview=start)))

    # --- undo / redo / restore ----------------------------------------------------------------

    def move(self, entry: Entry | None, what: str) -> None:
        """Show `entry` after undo / redo (None: nothing to do there)."""
        if entry is None:
            return
        self.motion = decode_motion(self.prior, entry.z, entry.settings)
        self._publish(Event("restore", self.snapshot(), f"{what}: {entry.label}"))
        self._after_commit()

    def replace_history(self, entries: list[Entry], index: int) -> None:
        """Open a project: its history replaces this one."""
        motion = decode_motion(self.prior, entries[index].z, entries[index].settings) if entries else None
        self.history.restore(entries, index)
        self.serial = max([self.serial] + [e.serial for e in entries])
        self.motion, self.error = motion, None
        self._publish(Event("restore", self.snapshot(), "opened project"))
        self._after_commit()
