"""The editing session: edits become criteria, a warm-started DNO worker that streams, an undo
history of latents, files and scripting. No GL, no GUI and no torch imports; see editing.session.Session."""

from editing.autosave import Recoverable, find_recoverable
from editing.constraints import Constraint
from editing.history import Entry, History
from editing.motion import Detail, EditConfig, EditError, Motion, Settings
from editing.session import Session
from editing.snapshot import Event, Snapshot, StepProgress

__all__ = ["Constraint", "Detail", "EditConfig", "EditError", "Entry", "Event", "History", "Motion", "Recoverable",
           "Session", "Settings", "Snapshot", "StepProgress", "find_recoverable"]
