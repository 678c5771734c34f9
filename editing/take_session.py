"""The take side of `editing.Session` (a mixin): opening a long take or a take project, in a new
session or in place of the session's document, and exporting onto the take's own rig.

A session edits either a clip (`editing.document.Document`, at most the prior's window) or a take
(`editing.take_document.TakeDocument`); opening a file in place (the GUI's File > Open,
`import_motion`, `open_project`) switches between the two on the worker thread.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from editing import files
from editing.document import Document
from editing.motion import EditError, Settings
from editing.snapshot import Event
from editing.take_document import TakeDocument
from editing.take_project import check_source, file_hash, is_take_project, load_take_project


def _project_take(path: Path, prior) -> tuple:
    """A take project's record and its source take (files.open_take), the source checked against its hash."""
    proj = load_take_project(path)
    check_source(proj, path)
    return proj, files.open_take(proj.take_path, int(prior.model.cfg.max_frames), proj.joint_map or None, True)


class TakeCommands:
    """Session methods about takes (they use the session's prior, store, worker and document)."""

    @property
    def is_take(self) -> bool:
        """Whether the session edits a long take (window by window) rather than a clip."""
        return self._take is not None  # set with the document it goes with (_use)

    @property
    def current_entry(self):
        """The history entry the shown edit ended on (its info: objective_cm, note, ...): the session's; on a
        take, the current entry of the window edited last (its constraints in that window's own frames).
        None before any edit."""
        if not self.is_take:
            return self.history.current
        window = self._doc.active
        return window.doc.history.current if window is not None else None

    @classmethod
    def _take_project(cls, path: Path, prior, allow_other_prior: bool, project: Path | None, **kw):
        """A session on the take a take project (or its autosave) at `path` edits, its edits restored (queued)."""
        from dno.prior.prior import Prior, load_prior

        prior = prior if isinstance(prior, Prior) else load_prior(prior)
        proj, take = _project_take(path, prior)
        s = cls(prior, take=take, **kw)
        s._store.take_file = (proj.take_path, proj.take_hash)
        s._submit("io", f"open {path.name}", lambda e: s._store.load_take(s._doc, path, allow_other_prior, project))
        return s

    def _use(self, document: Document | TakeDocument, take: tuple | None) -> None:
        """Make `document` the session's (worker thread, between commands) and publish its state."""
        self._doc.settled()
        self._doc, self._take, self._rig = document, take, None
        self._worker.use(document)
        self._publish(Event("restore", document.snapshot(), "opened"))

    def _take_document(self, take: tuple) -> TakeDocument:
        """A document on take (Take, TakeView) for this session: its settings, autosave, cancel (a window's
        fit stops at a cancel: the worker's epoch moved on) and the worker's queue (a grab with the drag
        already waiting computes no Jacobian ahead of it)."""
        return TakeDocument(self.prior, *take, self._publish, lambda: self._settings,
                            lambda: self._store.autosave(self._doc),
                            cancelled=lambda epoch: self._worker.epoch != epoch, waiting=lambda: self._worker.waiting())

    def _use_take(self, take: tuple, path: Path, digest: str) -> None:
        self._store.take_file = (path.resolve(), digest)
        self._use(self._take_document(take), take)

    def _use_clip(self) -> None:
        if self.is_take:
            self.history.restore([], -1)
            self._use(Document(self.prior, self.history, self._publish, self._store.autosave), None)

    def _import_file(self, epoch: int, path: Path, joints, label: str, settings: Settings) -> None:
        """Import a clip (as Document.import_joints), or open a take longer than the prior's window in place."""
        take = files.open_take(path, int(self.prior.model.cfg.max_frames))
        if take is not None:
            self._use_take(take, path, file_hash(path))
            return
        self._use_clip()
        self._doc.import_joints(epoch, joints, label, settings)

    def _open_project_file(self, epoch: int, path: Path, allow_other_prior: bool) -> None:
        """Open a clip project or a take project in place of the session's document."""
        if not is_take_project(path):
            self._use_clip()
            self._store.load(self._doc, path, allow_other_prior, path)
            return
        proj, take = _project_take(path, self.prior)
        self._use_take(take, proj.take_path, proj.take_hash)
        self._store.load_take(self._doc, path, allow_other_prior, path)

    def _rig_choice(self, rig: str | None, features: bool = False) -> str:
        if rig not in (None, "source", "t2m"):
            raise EditError(f"rig must be 'source' (the take's own) or 't2m' (the prior's 22 joints), got {rig!r}")
        if rig == "source" and not self.is_take:
            raise EditError("this session edits a clip, not a take: it exports on the t2m rig only (rig='t2m')")
        return rig or ("source" if self.is_take and not features else "t2m")

    def _take_edit(self) -> tuple[np.ndarray, np.ndarray]:
        """(original, edited) t2m joints (F20, 22, 3) of the take (worker thread)."""
        return self._doc.source, self._doc.edited_joints()
