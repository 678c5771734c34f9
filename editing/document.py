"""`Document`: the edited motion's history, its active run and the commands that change them.

Every command method runs on the session's worker thread (editing.worker), which is the only
writer; callers see the state through immutable `Snapshot`s published after every change.
- An edit changes the constraint set and starts a run from the current latent. An update of the
  running edit's constraint retargets that run (a drag streams targets into one run); any other
  command first commits it ("superseded"), so every edit becomes exactly one history entry.
- A gesture (`grab`) makes the later commits of its constraint replace each other: one drag, one
  undo step. Any command but an update of that constraint ends it (`_enter`).
- Whole-motion tasks and imports run to the end before the next command is taken.
- A run cancelled (epoch bumped) is dropped without a trace. A refused command (EditError) leaves
  the document as it was: every command validates before it changes anything.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from dno.optim.run import Interrupted, Problem, Run, prefetch
from editing import constraints as cons
from editing import drags, problems
from editing.constraints import Constraint, find
from editing.history import Alternative, Entry, History, latent_array
from editing.motion import EditConfig, EditError, Motion, Settings
from editing.problems import EditPlan, decode, refused, upsert
from editing.release import ReleaseCommands
from editing.snapshot import Event, Snapshot
from editing.whole_motion import TaskSeries, WholeMotionCommands

Builder = Callable[[Motion, tuple[Constraint, ...]], Constraint]  # a constraint from the motion it applies to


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
    preview: Motion
    plan: EditPlan | None = None  # an edit's problem and its parts
    info: dict = field(default_factory=dict)
    started: float = field(default_factory=time.perf_counter)
    goal: np.ndarray | None = None  # an import's joints (F, 22, 3): what the fit's detail offsets restore
    series: TaskSeries | None = None  # a task run for several seeds, one run after another


class Document(WholeMotionCommands, ReleaseCommands):
    """History, motion, active run, prefetch and gesture; its methods are the commands (also editing.whole_motion,
    editing.release)."""

    def __init__(self, prior, history: History, publish: Callable[[Event], None], after_change: Callable[[], None]):
        self.prior, self.history = prior, history
        self._publish, self._after_change = publish, after_change
        self.motion: Motion | None = None
        self.active: Active | None = None
        self.prefetched = None  # a dno.optim.run.Prefetch from the last grab
        self.gesture: str | None = None  # the constraint id of the open drag gesture
        self._gesture_serials: set[int] = set()  # entries that gesture committed
        self._gesture_before: Motion | None = None  # the motion before that gesture's first commit
        self.serial = self.version = 0
        self.error: str | None = None
        self._errors: list[EditError] = []
        self._errors_lock = threading.Lock()
        self._obstacles = itertools.count(1)

    # --- reading ------------------------------------------------------------------------------

    @property
    def current(self) -> Entry:
        entry = self.history.current
        if entry is None or self.motion is None:
            raise EditError("there is no motion yet: open a file, or generate one first")
        return entry

    def _working(self) -> tuple[Motion, np.ndarray, tuple[Constraint, ...], Settings]:
        """(motion, z, constraints, settings) an edit builds on: the committed state."""
        entry = self.current
        return self.motion, entry.z, entry.constraints, entry.settings

    def _pending(self) -> tuple[Motion, tuple[Constraint, ...]]:
        """The motion and constraints a command is checked against before it settles a running edit (same length)."""
        if self.active is not None:
            return self.active.start, self.active.constraints
        motion, _, current, _ = self._working()
        return motion, current

    def snapshot(self, preview: Motion | None = None, last_step=None) -> Snapshot:
        self.version += 1
        a, entry, h = self.active, self.history.current, self.history
        progress = min(1.0, a.run.steps / max(1, a.run.problem.budget)) if a is not None and a.kind != "edit" else None
        obj = a.run.objective if a is not None else np.inf
        series = a.series if a is not None else None
        return Snapshot(self.version, self.motion, preview, last_step, a.label if a else "", a is not None,
                        a.run.steps if a else 0, None if not np.isfinite(obj) else obj * 100.0, progress,
                        a.constraints if a else (entry.constraints if entry else ()), tuple(h.labels()), h.index,
                        entry.serial if entry else -1, self.error, h.can_undo, h.can_redo,
                        alternatives=tuple(x.label for x in entry.alternatives) if entry else (),
                        chosen=entry.chosen if entry else 0,
                        seed_of=(len(series.done) + 1, len(series.seeds)) if series is not None else None,
                        before=self._gesture_before if self.amending() else None)

    def amending(self) -> bool:
        """Whether the active run's commit will replace the current entry (`_replaces_current`): a drag
        gesture's run after the gesture's first commit."""
        return self.active is not None and self._replaces_current(self.active.key)

    def _replaces_current(self, key: str | None) -> bool:
        """The gesture rule: a commit of the open gesture's constraint replaces the entry that gesture committed."""
        current = self.history.current
        return (key is not None and key == self.gesture and current is not None
                and current.serial in self._gesture_serials)

    def next_obstacle(self) -> int:
        """A number for a new obstacle (any thread)."""
        return next(self._obstacles)

    def take_errors(self) -> list[EditError]:
        """The refusals since the last call (any thread)."""
        with self._errors_lock:
            errors, self._errors = self._errors, []
        return errors

    # --- the worker's protocol ----------------------------------------------------------------

    def has_work(self) -> bool:
        return self.active is not None

    def blocks(self) -> bool:
        """The active run must finish before the next command (tasks and imports)."""
        return self.active is not None and self.active.kind != "edit"

    def drop(self, epoch: int) -> None:
        """Abandon the active run if it was started before a cancel (epoch changed)."""
        if self.active is not None and self.active.epoch != epoch:
            label, self.active, self.hurried = self.active.label, None, None
            self._publish(Event("cancel", self.snapshot(), f"cancelled {label}"))

    def step(self, epoch: int, cancelled: Callable[[], bool]) -> None:
        a = self.active
        # the worker takes every queued command before a step: a drag with no newer target has settled
        reason = a.run.reason or ("settled" if a.run.settled else "")
        if reason and not cancelled():
            self._finish(reason)
            return
        try:  # a release or a cancel abandons the step in flight: the run stays as it was
            with refused():
                progress = a.run.step(lambda: self.hurried is a or cancelled())
        except Interrupted:  # once: a hurry that came after its release (a new run of that key) costs one step
            self.hurried = None
            return
        # a drag shows its kinematic pose of the run's result, a task its warped result; a reverted step keeps the last
        a.preview = drags.drag_preview(a.plan, a.run.preview) or self._warped_preview(a) or a.run.preview or a.preview
        self._publish(Event("step", replace(self.snapshot(a.preview, progress), result=a.run.preview)))
        reason = a.run.reason
        if reason and not cancelled():
            self._finish(reason)

    def fail(self, what: str | None, e: Exception) -> None:
        """Report a refused command (what: its label) or a failed run step (what None)."""
        err = e if isinstance(e, EditError) else \
            EditError(f"internal error in {what or 'the running optimisation'}: {type(e).__name__}: {e}")
        if what is None:
            self.active = None  # a run that raised is abandoned, not committed
        with self._errors_lock:
            self._errors.append(err)
        self.error = str(err)
        self._publish(Event("error", self.snapshot(), self.error))

    # --- committing ---------------------------------------------------------------------------

    def _enter(self, key: str | None = None) -> None:
        """The gesture rule: any command but an update of the open gesture's constraint ends it."""
        if key is None or key != self.gesture:
            self.gesture, self._gesture_serials, self._gesture_before = None, set(), None

    def _commit(self, z: np.ndarray, constraints: tuple[Constraint, ...], settings: Settings, label: str,
                seed: int = 0, info: dict | None = None, key: str | None = None,
                alternatives: tuple[Alternative, ...] = ()) -> None:
        """Decode z, push a new entry (dropping the redo branch) and publish it. A commit of the open
        gesture's constraint replaces that gesture's previous entry. With alternatives, z is the last."""
        motion = decode(self.prior, z, settings)
        self.serial += 1
        entry = Entry(z, constraints, settings, label, seed, dict(info or {}), self.serial, alternatives,
                      max(len(alternatives) - 1, 0))
        in_gesture = key is not None and key == self.gesture
        if self._replaces_current(key):
            self.history.replace_current(entry)
        else:
            if in_gesture:
                self._gesture_before = self.motion
            self.history.push(entry)
        if in_gesture:
            self._gesture_serials.add(entry.serial)
        self.motion, self.error = motion, None
        self._publish(Event("commit", self.snapshot(), label))
        self._after_change()

    def _finish(self, reason: str) -> None:
        """Commit the active run's newest shown latent as one entry."""
        a, self.active = self.active, None
        if a.run.last is None and a.run.steps > 0 and reason not in ("superseded", "released"):
            raise EditError(f"{a.label}: every optimisation step gave a non-finite motion, so nothing was "
                            f"changed; move the target closer or undo the last edits")
        info = {**a.info, "reason": reason, "steps": a.run.steps, "seconds": round(time.perf_counter() - a.started, 4)}
        if np.isfinite(a.run.objective):
            info["objective_cm"] = round(a.run.objective * 100.0, 4)
        settings = a.settings
        if a.kind == "edit":  # a kinematic drag commits its pose as detail offsets of the run's latent
            settings, shaped = drags.drag_commit(a.plan, a.run.preview, settings)
            info = {**info, "run_objective_cm": info.get("objective_cm"), **shaped} if shaped else info
            info["note"] = drags.miss_note(a.plan, info)  # why it ended above its tolerance, if it did
        if a.goal is not None and settings.edit.keep_detail:
            settings = problems.with_detail(self.prior, a.run.shown_z, settings, a.goal)
            info["fit_cm"] = round(float(np.linalg.norm(settings.detail.offsets, axis=-1).mean()) * 100.0, 4)
        if a.series is not None:
            self._seed_done(a, info)
            return
        self._commit(a.run.shown_z, a.constraints, settings, a.label, a.seed, info, a.key if a.kind == "edit" else None)

    def _settle(self) -> None:
        """Before a command other than a coalescing update: commit a running edit (superseded)."""
        if self.active is not None:
            try:
                self._finish("superseded")
            except EditError as e:  # the superseded edit failed; the new command still runs
                self.fail("the running optimisation", e)

    def _start(self, kind: str, key: str | None, label: str, z0: np.ndarray, problem: Problem,
               constraints: tuple[Constraint, ...], settings: Settings, seed: int, epoch: int,
               start: Motion | None = None, plan: EditPlan | None = None, goal: np.ndarray | None = None,
               series: TaskSeries | None = None) -> None:
        z0 = latent_array(z0)
        start = start if start is not None else decode(self.prior, z0, settings)
        with refused():
            run = Run(self.prior, settings.decoding, z0, problem)
        self.active = Active(run, kind, key, label, constraints, settings, seed, epoch, start, start, plan, goal=goal,
                             series=series)
        self._publish(Event("step", self.snapshot(preview=start)))

    def _start_edit(self, epoch: int, key: str, label: str, constraints: tuple[Constraint, ...], changed: Constraint,
                    edit: EditConfig, terms: problems.Terms | None = None) -> None:
        motion, z, _, settings = self._working()
        settings = replace(settings, edit=edit)  # the entry's decoding (a latent's meaning), the session's edits
        plan = problems.plan_edit(settings, motion, z, constraints, changed, terms)
        self._start("edit", key, label, z, plan.problem, constraints, settings, self.current.seed, epoch, motion, plan)

    # --- constraint edits ---------------------------------------------------------------------

    def upsert(self, epoch: int, key: str, label: str, source: Constraint | Builder, run: bool,
               edit: EditConfig) -> None:
        """Add or change constraint `key` (given, or built from the motion); optimise for it (run) or record it."""
        self._enter(key)
        base, pending = self._pending()
        c = source(base, pending) if callable(source) else source
        c, note = drags.within_reach(c, base.joints)  # a drag beyond the limb's reach: to its reach limit
        terms = c.terms(base.frames)  # validates before anything changes
        a = self.active
        if a is not None and a.kind == "edit" and a.key == key and run:
            a.plan = a.plan.retarget(c, terms)
            a.run.retarget(a.plan.problem)
            a.constraints, a.label = a.plan.constraints, label
            a.info.update(drags.reach_info(c, note))
            return
        settled = a is not None
        self._settle()
        motion, z, current, settings = self._working()
        if settled and callable(source):  # built on the committed motion: a pin holds what is there now
            c = source(motion, current)
            terms = c.terms(motion.frames)
        constraints = upsert(current, c)
        if not run:
            self._commit(z, constraints, settings, label, self.current.seed, {"reason": "recorded"})
            return
        self._start_edit(epoch, key, label, constraints, c, edit, terms)
        self.active.info.update(drags.reach_info(c, note))
        self.active.run.adopt(self.prefetched)
        self.prefetched = None

    def grab(self, epoch: int, joint: int, frame: int, hold: tuple[int, int] | None, edit: EditConfig) -> None:
        """A handle was grabbed: open a gesture (its drags commit as one history entry) and compute the
        Gauss-Newton Jacobian of dragging it while the user has not moved yet, so the drag's first
        update needs no backward pass (skipped while an optimisation runs)."""
        if self.history.current is None:
            return
        self._enter(None)
        self.gesture = cons.drag(joint, frame, (0.0, 0.0, 0.0), hold).id  # also checks hold
        if self.active is not None:
            return
        motion, z, current, settings = self._working()
        c = cons.drag(joint, frame, tuple(float(v) for v in motion.joints[frame, joint]), hold)
        settings = replace(settings, edit=edit)
        plan = problems.plan_edit(settings, motion, z, upsert(current, c), c)
        with refused():
            self.prefetched = prefetch(self.prior, settings.decoding, plan.problem)

    def remove(self, epoch: int, cid: str) -> None:
        self._enter()
        find(self._pending()[1], cid)
        self._settle()
        _, z, current, settings = self._working()
        c = find(current, cid)
        self._commit(z, tuple(x for x in current if x.id != cid), settings, f"remove {c.label}", self.current.seed)

    def set_enabled(self, epoch: int, cid: str, enabled: bool | None, edit: EditConfig) -> None:
        """Toggle (enabled None) or set a constraint; turning one on optimises for it."""
        self._enter(cid)
        find(self._pending()[1], cid)
        self._settle()
        _, z, current, settings = self._working()
        c = find(current, cid)
        on = (not c.enabled) if enabled is None else enabled
        if on == c.enabled:
            return
        constraints = tuple(x.with_enabled(on) if x.id == cid else x for x in current)
        label = f"{'enable' if on else 'disable'} {c.label}"
        if not on:
            self._commit(z, constraints, settings, label, self.current.seed)
            return
        self._start_edit(epoch, cid, label, constraints, c.with_enabled(True), edit)

    def set_weight(self, epoch: int, cid: str, weight: float, edit: EditConfig) -> None:
        """Change a constraint's weight; an enabled one is optimised for again under the new weight."""
        self._enter(cid)
        cons.check_weight(weight)
        find(self._pending()[1], cid)
        self._settle()
        _, z, current, settings = self._working()
        c = find(current, cid)
        if c.weight == float(weight):
            return
        c = c.with_weight(weight)
        constraints = tuple(c if x.id == cid else x for x in current)
        label = f"weight {weight:g} for {c.label}"
        if not c.enabled:
            self._commit(z, constraints, settings, label, self.current.seed)
            return
        self._start_edit(epoch, cid, label, constraints, c, edit)

    def choose(self, epoch: int, index: int) -> None:
        """Show alternative `index` of the current entry (a task run for several seeds) in its place:
        no new undo step; the redo branch, built on the alternative shown before, is dropped."""
        self._enter()
        self._settle()
        entry = self.current
        if not 0 <= index < len(entry.alternatives):
            raise EditError(f"the current history entry has {len(entry.alternatives)} alternatives, so there is "
                            f"no alternative {index}; run a task for several seeds to get some")
        if index == entry.chosen:
            return
        self.serial += 1
        chosen = entry.choose(index, self.serial)
        self.history.replace_current(chosen)
        self.motion, self.error = decode(self.prior, chosen.z, chosen.settings), None
        self._publish(Event("commit", self.snapshot(), chosen.label))
        self._after_change()

    # --- undo / redo / restore ----------------------------------------------------------------

    def undo(self, epoch: int) -> None:
        self._enter()
        self._settle()
        self._move(self.history.undo(), "undo")

    def redo(self, epoch: int) -> None:
        self._enter()
        self._settle()
        self._move(self.history.redo(), "redo")

    def _move(self, entry: Entry | None, what: str) -> None:
        """Show `entry` after undo / redo (None: nothing to do there)."""
        if entry is None:
            return
        self.motion = decode(self.prior, entry.z, entry.settings)
        self._publish(Event("restore", self.snapshot(), f"{what}: {entry.label}"))
        self._after_change()

    def settled(self) -> History:
        """The committed history after a running edit is committed (for saving and exporting)."""
        self._enter()
        self._settle()
        return self.history

    def current_motion(self) -> Motion:
        """The committed current motion (an EditError when there is none yet)."""
        self.settled()
        self.current  # noqa: B018 — raises a clear error when there is no motion
        return self.motion

    def replace_history(self, entries: list[Entry], index: int) -> None:
        """Open a project: its history replaces this one (call `settled()` first)."""
        motion = decode(self.prior, entries[index].z, entries[index].settings) if entries else None
        self.history.restore(entries, index)
        self.serial = max([self.serial] + [e.serial for e in entries])
        self.motion, self.error = motion, None
        numbers = [int(c.id.split(":")[1]) for e in entries for c in e.constraints if c.kind == "obstacle"]
        self._obstacles = itertools.count(max(numbers, default=0) + 1)
        self._publish(Event("restore", self.snapshot(), "opened project"))
        self._after_change()
