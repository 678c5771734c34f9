"""Where a document lives on disk: its project file, its autosave, and the autosave it was recovered
from. The session's worker calls these between commands; the disk work of an autosave runs on
editing.autosave's own thread."""

from __future__ import annotations

import os
import time
from pathlib import Path

from editing import files
from editing.autosave import Autosaver, read_meta
from editing.document import Document
from editing.history import History
from editing.motion import EditError
from editing.take_document import TakeDocument
from editing.take_project import TakeProject, load_take_project, save_take_project


class ProjectStore:
    """The project path (None: untitled), the autosave (off, fixed or beside the project) and the
    prior's fingerprint a project records. autosave: True, a path, or False."""

    def __init__(self, prior, history: History, autosave: bool | str | Path = True):
        self.prior, self.history = prior, history
        self.project: Path | None = None
        fixed = Path(autosave) if isinstance(autosave, (str, Path)) else None
        self.autosaver = Autosaver(fixed) if autosave else None
        self.recovered: Path | None = None  # the autosave this session was recovered from
        self.take_file: tuple[Path, str] | None = None  # a take session's source: (path, sha256)
        self._prior_id: str | None = None

    @property
    def prior_id(self) -> str:
        if self._prior_id is None:
            self._prior_id = files.prior_id(self.prior)
        return self._prior_id

    @property
    def autosave_file(self) -> Path | None:
        return self.autosaver.file if self.autosaver is not None else None

    def recovery_project(self, path: Path) -> Path | None:
        """The project an autosave `path` belongs to (None: untitled); remembers it as recovered from."""
        meta = read_meta(path)
        self.recovered = path
        return Path(meta["project"]) if meta.get("project") else None

    def load(self, document: Document, path: Path, allow_other_prior: bool, project: Path | None) -> None:
        """Replace the document's history with the project file's at `path`; `project` becomes this
        session's project (None: untitled)."""
        proj = files.load_project(path)
        if proj.prior_id and proj.prior_id != self.prior_id and not allow_other_prior:
            raise EditError(f"{path} was made with prior {proj.prior_id}, this session runs prior {self.prior_id}: "
                            f"its latents would decode to other motions; open it with that prior, or pass "
                            f"allow_other_prior=True to decode them with this one")
        document.settled()
        old, self.project = self.project, project  # set first: the autosave after the restore goes beside it
        try:
            document.replace_history(proj.entries, proj.index)
        except EditError:
            self.project = old
            raise

    def save(self, document: Document | TakeDocument, target: Path) -> None:
        if isinstance(document, TakeDocument):
            save_take_project(target, self._take_state(document, True))
            self.project = target
            return
        history = document.settled()
        files.save_project(target, list(history.entries), history.index, self.prior_id, self.meta())
        self.project = target

    def meta(self) -> dict:
        return {"pid": os.getpid(), "project": str(self.project) if self.project else None, "saved_at": time.time()}

    def _take_state(self, document: TakeDocument, settle: bool) -> TakeProject:
        return document.project_state(*self.take_file, self.prior_id, self.meta(), settle)

    def load_take(self, document: TakeDocument, path: Path, allow_other_prior: bool, project: Path | None) -> None:
        """Restore a take project's windows and edits into `document` (a session on the project's take)."""
        proj = load_take_project(path)
        if proj.prior_id and proj.prior_id != self.prior_id and not allow_other_prior:
            raise EditError(f"{path} was made with prior {proj.prior_id}, this session runs prior {self.prior_id}; "
                            f"open it with that prior, or pass allow_other_prior=True")
        document.restore(proj)
        self.project = project

    def autosave(self, document: TakeDocument | None = None) -> None:
        """After a commit / undo / redo (worker thread): queue a save of the whole history (of a take
        document: its windows' histories and the take's path and hash)."""
        if self.autosaver is not None and document is not None:
            state = self._take_state(document, False)
            self.autosaver.request_write(self.project, lambda target: save_take_project(target, state))
        elif self.autosaver is not None:
            self.autosaver.request(self.project, list(self.history.entries), self.history.index, self.prior_id,
                                   self.meta())

    def flush(self, timeout: float | None) -> None:
        if self.autosaver is not None:
            self.autosaver.saver.flush(timeout)

    def close(self, keep_autosave: bool) -> None:
        if self.autosaver is not None:
            self.autosaver.close(remove=not keep_autosave)
        if not keep_autosave and self.recovered is not None:
            self.recovered.unlink(missing_ok=True)
