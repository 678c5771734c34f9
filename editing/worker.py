"""The session's worker thread: one command queue, one torch thread, cancellation by epochs.

Callers put `Command`s on the queue and return at once. The worker takes the next command, or,
when the queue is empty and a DNO run is active, takes the run's next step; commands come first so
that a stream of drag updates is folded into the running optimisation between its steps.
`cancel()` bumps the epoch: every command queued before it is dropped and a run started before it
is abandoned before its next step. A `Gate` (a test hook) lets a test decide exactly how many
units of work (commands and steps) the worker may do, which makes interleavings reproducible.
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from dno.optim.run import set_threads
from editing.motion import EditError

log = logging.getLogger(__name__)


@dataclass(eq=False)
class Command:
    """A unit of work for the worker. kind: "edit" | "grab" | "commit" | "task" | "import" | "undo" |
    "redo" | "io"; key: the constraint id an edit changes (the document decides what coalesces)."""

    kind: str
    label: str
    execute: Callable[[int], None]  # called with the epoch it runs in
    key: str | None = None
    epoch: int = 0
    submitted: float = field(default_factory=time.perf_counter)


class Gate:
    """Test hook: the worker passes the gate before every command and every DNO step.

    `allow(n, idle)` lets it pass n more times, then returns once it waits at the gate again or has
    no work left (`idle()` true); unused passes are withdrawn, so nothing runs between calls.
    """

    def __init__(self):
        self._cv = threading.Condition()
        self._permits = 0
        self._parked = False
        self._open = False

    def open(self) -> None:
        """Stop gating for good (used when the session closes)."""
        with self._cv:
            self._open = True
            self._cv.notify_all()

    def pass_(self) -> None:
        with self._cv:
            if self._open:
                return
            self._parked = True
            self._cv.notify_all()
            while self._permits <= 0 and not self._open:
                self._cv.wait()
            self._permits -= 1
            self._parked = False

    def refund(self) -> None:
        """Give back a pass the worker took but found nothing to do with (its work was cancelled)."""
        with self._cv:
            self._permits += 1

    def allow(self, n: int, idle: Callable[[], bool], timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        with self._cv:
            self._permits = n
            self._cv.notify_all()
            while not (self._permits == 0 and self._parked):
                if idle() and not self._parked:
                    break
                if time.monotonic() > deadline:
                    raise TimeoutError("the worker neither parked at the gate nor went idle")
                self._cv.wait(0.001)
            self._permits = 0


class Steppable(Protocol):
    """What the worker runs besides commands (editing.document.Document)."""

    def has_work(self) -> bool:
        """A run is active and wants steps."""

    def blocks(self) -> bool:
        """The active run must finish before the next command (tasks, imports)."""

    def step(self, epoch: int, cancelled: Callable[[], bool]) -> None:
        """One step of the active run; cancelled() tells whether a cancel came since `epoch`."""

    def drop(self, epoch: int) -> None:
        """Abandon an active run started before `epoch` (a cancel)."""

    def fail(self, what: str | None, error: Exception) -> None:
        """Report an EditError (or an unexpected exception) of command `what` (None: a run step)."""


class Worker:
    """The thread that owns all torch work of a session: it executes the queued commands and, between
    them, steps the document's active run."""

    def __init__(self, document: Steppable, gate: Gate | None = None, threads: int | None = None,
                 name: str = "dno-session"):
        self._doc = document
        self.gate, self._threads = gate, threads
        self._cv = threading.Condition()
        self._queue: deque[Command] = deque()
        self._epoch = 0
        self._busy = False
        self._stop = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    # --- caller side --------------------------------------------------------------------------

    @property
    def epoch(self) -> int:
        with self._cv:
            return self._epoch

    def submit(self, cmd: Command) -> None:
        with self._cv:
            if self._stop:
                raise EditError("the session is closed; open a new one")
            cmd.epoch = self._epoch
            self._queue.append(cmd)
            self._busy = True
            self._cv.notify_all()

    def cancel(self) -> int:
        """Drop every queued command and the active run; returns the number of commands dropped."""
        with self._cv:
            dropped = len(self._queue)
            self._queue.clear()
            self._epoch += 1
            self._cv.notify_all()
            return dropped

    def waiting(self) -> bool:
        """Commands are queued (any thread): what the worker starts now delays them."""
        with self._cv:
            return bool(self._queue)

    def idle(self) -> bool:
        """No queued command, no active run and nothing executing."""
        with self._cv:
            return not self._busy

    def wait(self, timeout: float | None = None) -> bool:
        """Block until idle; False on timeout."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while self._busy:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cv.wait(left)
        return True

    def close(self, timeout: float = 10.0) -> None:
        self.cancel()
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self.gate is not None:
            self.gate.open()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def use(self, document: Steppable) -> None:
        """Step `document` from now on (called by a command on the worker thread: a session that opens
        a take in place of its clip)."""
        self._doc = document

    @property
    def thread(self) -> threading.Thread:
        return self._thread

    # --- worker side --------------------------------------------------------------------------

    def _loop(self) -> None:
        if self._threads:
            set_threads(self._threads)
        while True:
            with self._cv:
                while not self._queue and not self._doc.has_work() and not self._stop:
                    self._busy = False
                    self._cv.notify_all()
                    self._cv.wait()
                if self._stop:
                    self._busy = False
                    self._cv.notify_all()
                    return
            if self.gate is not None:
                self.gate.pass_()
            if not self._work() and self.gate is not None:
                self.gate.refund()

    def _work(self) -> bool:
        """Execute the next command or run step; False when cancellation left nothing to do."""
        cmd = None
        try:
            self._doc.drop(self.epoch)
            with self._cv:
                epoch = self._epoch  # commands in the queue are all of this epoch (cancel empties it)
                if self._queue and not (self._doc.has_work() and self._doc.blocks()):
                    cmd = self._queue.popleft()
            if cmd is not None:
                cmd.execute(epoch)
            elif self._doc.has_work():
                self._doc.step(epoch, lambda: self.epoch != epoch)
            else:
                return False
        except EditError as e:
            self._doc.fail(cmd.label if cmd else None, e)
        except Exception as e:  # noqa: BLE001 — the worker must survive a bug in one command and report it
            log.error("unexpected error in %s: %s", cmd.label if cmd else "a DNO step", traceback.format_exc())
            self._doc.fail(cmd.label if cmd else None, e)
        return True
