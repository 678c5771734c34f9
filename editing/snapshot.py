"""What the session publishes: `Snapshot` (the state any thread may read) and `Event` (to listeners)."""

from __future__ import annotations

from dataclasses import dataclass

from dno.optim.run import StepProgress
from editing.constraints import Constraint
from editing.motion import Motion

__all__ = ["Event", "Snapshot", "StepProgress"]


@dataclass(frozen=True, eq=False)
class Snapshot:
    """What a caller may read at any moment. `motion` is the committed current motion; `preview` the
    newest motion streamed by a running optimisation (None when none runs); `shown` the one to draw."""

    version: int = 0
    motion: Motion | None = None
    preview: Motion | None = None
    last_step: StepProgress | None = None  # the newest step of the active run, as plain numbers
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
    can_undo: bool = False  # as the history said when this was published
    can_redo: bool = False
    alternatives: tuple[str, ...] = ()  # labels of the current entry's alternatives (a task run for several seeds)
    chosen: int = 0  # the alternative the current entry shows
    seed_of: tuple[int, int] | None = None  # (k, n): the running task is on its k-th seed of n
    result: Motion | None = None  # the running edit's newest decoded motion (a drag's preview is shaped from it)
    # when the running job's commit replaces the current entry (a drag gesture's run after its first commit):
    # the motion before the gesture, which is what that job changes; None otherwise (then it is `motion`)
    before: Motion | None = None

    @property
    def shown(self) -> Motion | None:
        return self.preview if self.preview is not None else self.motion


@dataclass(frozen=True, eq=False)
class Event:
    """Sent to listeners (on the worker thread): kind is "step" | "commit" | "cancel" | "error" |
    "restore" | "saved"."""

    kind: str
    snapshot: Snapshot
    message: str = ""
