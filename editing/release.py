"""The mouse release of a drag, a command of `editing.document.Document`: a kinematic drag commits at
once what the editor shows for its final target, without waiting for the prior's step in flight.

While a drag's run streams, the viewport shows the run's newest result with the dragged limb put at
the newest target (editing.drags); a release commits exactly that pose (drags.drag_commit of the
same result and target). `hurry`, called on the caller's thread as the release is queued, makes the
step in flight stop between Jacobian rows (dno.optim.gauss_newton.Interrupted), so the worker takes
the release within one backward pass instead of after a whole Gauss-Newton step (up to ~1 s).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from editing.document import Active


class ReleaseCommands:
    """`release` (worker thread) and `hurry` (any thread) of the Document; `hurried` is the active run
    whose step in flight is abandoned (Document.step stops it), None when none is."""

    active: Active | None
    hurried: Active | None = None

    def release(self, epoch: int, key: str) -> None:
        """The mouse let go of drag `key`: a kinematic drag commits what is shown at once (the run's newest
        result, the limb at the final target: drags.drag_commit), whether or not a step saw that target;
        other edits (a plain prior drag) go on."""
        self._enter(key)
        self.hurried = None
        if self._drag_of(key) is not None:
            self._finish("released")

    def hurry(self, key: str) -> None:
        """Any thread, as a release of `key` is queued: abandon the kinematic drag's step in flight."""
        if (a := self._drag_of(key)) is not None:
            self.hurried = a

    def _drag_of(self, key: str) -> Active | None:
        """The active run if it is kinematic drag `key` (read once: `hurry` asks from another thread)."""
        a = self.active
        return a if a is not None and a.kind == "edit" and a.key == key and a.settings.edit.kinematic else None
