"""The session's owner: creates it off the GUI thread (loading a prior takes seconds), opens the
file or the shipped default motion, and swaps it when an autosave is recovered.

The GUI reads `host.session` each frame; it is None until loading has finished (or failed, with
`host.error` saying why). app/ reaches editing/ only through `editing.Session` and friends.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parent.parent
SHIPPED_PRIOR = ROOT / "assets" / "prior.pt"
TRAINING_CHECKPOINT = ROOT / "runs" / "prior" / "last.pt"


EDITOR_THREADS = 1  # torch threads of the editor's worker: the GUI and rasteriser need a core (docs/EDITOR.md)


@dataclass(frozen=True)
class DefaultMotion:
    """What the editor opens with when no file is given: a seeded sample of the prior."""

    seed: int = 2
    frames: int = 120
    content: str | None = "walk"


DEFAULT_MOTION = DefaultMotion()


def default_prior() -> Path:
    """The shipped prior, or while it is still being trained, the training run's checkpoint."""
    if SHIPPED_PRIOR.exists():
        return SHIPPED_PRIOR
    if TRAINING_CHECKPOINT.exists():
        log.warning("%s is missing; using the training checkpoint %s", SHIPPED_PRIOR, TRAINING_CHECKPOINT)
        return TRAINING_CHECKPOINT
    raise FileNotFoundError(f"no prior: neither {SHIPPED_PRIOR} nor {TRAINING_CHECKPOINT} exists; train one with "
                            f"`python -m dno.prior.train` or pass --prior FILE")


def open_default(session, motion: DefaultMotion = DEFAULT_MOTION) -> None:
    """Queue the default motion on `session` (unlabelled if the prior does not know the label)."""
    rig = session.rig
    content = motion.content if motion.content in rig.contents else None
    session.generate(seed=motion.seed, frames=min(motion.frames, rig.max_frames), content=content)


class Host:
    """Owns the editing session. `make` builds a Session (on a background thread by `start`)."""

    def __init__(self, make: Callable[[], object], open_path: Path | None = None,
                 default: DefaultMotion | None = DEFAULT_MOTION, find_recoverable: bool = True) -> None:
        self._make, self.open_path, self.default = make, open_path, default
        self._find_recoverable = find_recoverable
        self.session = None
        self.error: str | None = None
        self.status = "loading the prior..."
        self.recoverable: list = []
        self._thread: threading.Thread | None = None
        self._listeners: list[Callable[[object], None]] = []

    @classmethod
    def for_prior(cls, prior: str | Path | None = None, open_path: Path | None = None, autosave: bool = True,
                  threads: int | None = EDITOR_THREADS, **kw) -> Host:
        """A host that loads `prior` (default: `default_prior()`) into a Session."""
        def make():
            from editing import Session

            return Session(Path(prior) if prior else default_prior(), autosave=autosave, threads=threads)

        return cls(make, open_path, **kw)

    @classmethod
    def ready(cls, session, open_path: Path | None = None, default: DefaultMotion | None = None) -> Host:
        """A host around an existing session (tests, scripts); opens `open_path` / `default` at once."""
        host = cls(lambda: session, open_path, default, find_recoverable=False)
        host._load()
        return host

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._load, name="dno-studio-load", daemon=True)
        self._thread.start()

    def _load(self) -> None:
        try:
            session = self._make()
            self.status = "opening..."
            if self.open_path is not None:
                self._open_first(session, self.open_path)
            elif self.default is not None:
                open_default(session, self.default)
            if self._find_recoverable:
                from editing import find_recoverable

                self.recoverable = list(find_recoverable())
        except Exception as e:  # noqa: BLE001 — a failed load becomes a message, never a crash
            log.exception("loading the session failed")
            self.error = f"could not start the editing session: {type(e).__name__}: {e}"
            self.status = "failed"
            return
        self.status = "ready"
        self._set(session)

    @staticmethod
    def _open_first(session, path: Path) -> None:
        if path.suffix.lower() == ".dno":
            session.open_project(path)
        else:
            session.import_motion(path)

    def _set(self, session) -> None:
        self.session = session
        for fn in list(self._listeners):
            fn(session)

    def on_session(self, fn: Callable[[object], None]) -> None:
        """Call fn(session) whenever the session is (re)placed (now, if there is one)."""
        self._listeners.append(fn)
        if self.session is not None:
            fn(self.session)

    def recover(self, autosave: Path) -> None:
        """Replace the session by one on the history of `autosave` (same prior)."""
        from editing import Session

        old = self.session
        new = Session.recover(autosave, prior=old.prior if old is not None else None, threads=EDITOR_THREADS)
        if old is not None:
            old.close(keep_autosave=True)
        self.recoverable = [r for r in self.recoverable if Path(r.path) != Path(autosave)]
        self._set(new)

    def discard(self, autosave: Path) -> None:
        """Delete the recoverable autosave at `autosave` and drop it from `recoverable`."""
        from editing.autosave import discard

        for r in [r for r in self.recoverable if Path(r.path) == Path(autosave)]:
            discard(r)
        self.recoverable = [r for r in self.recoverable if Path(r.path) != Path(autosave)]

    def wait_loaded(self, timeout: float | None = None) -> bool:
        if self._thread is not None:
            self._thread.join(timeout)
        return self.session is not None

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
