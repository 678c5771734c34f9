"""The editor's toasts: short readable sentences that go away by themselves (and have a close button).

`readable` turns what went wrong into a sentence a user can act on: a refused edit (EditError)
says why in the session's words; anything else is a bug, reported as such with the details left
to the log (no Python argument names or tracebacks in the window).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

# what the UI was doing (AppState.act's `what`), as the end of "Could not ..."
ACTIONS = {
    "drag": "move the joint", "grab": "grab the joint", "pin": "pin the joint", "unpin": "unpin the joint",
    "keyframe": "keyframe the pose", "undo": "undo", "redo": "redo", "cancel": "cancel the optimisation",
    "toggle constraint": "switch the constraint", "set weight": "change the weight",
    "remove constraint": "delete the constraint", "root path": "set the root path", "add obstacle": "add the obstacle",
    "move obstacle": "move the obstacle", "optimizer settings": "change the settings",
    "DDIM steps": "change the settings",
    "history": "go to that history entry", "recover": "recover the autosave", "open project": "open the project",
    "import": "open the motion", "save": "save the project", "export BVH": "export the BVH",
    "export .npy": "export the .npy", "export PNG": "export the PNG", "export MP4": "export the MP4",
    "generate": "generate", "in-between": "make the in-between", "blend": "blend", "complete": "complete the motion",
    "refine": "refine the motion", "choose": "switch to that alternative",
}


def sentence(text: str) -> str:
    """`text` as a sentence: a capital first letter and a full stop."""
    text = text.strip()
    if not text:
        return text
    text = text[0].upper() + text[1:]
    return text if text[-1] in ".!?" else text + "."


def readable(what: str, error: Exception) -> str:
    """What to tell the user when `what` (an AppState.act label) raised `error`."""
    action = ACTIONS.get(what, what)
    if type(error).__name__ == "EditError":  # the session's own refusals say what to do
        return sentence(f"Could not {action}: {error}")
    log.error("%s failed", what, exc_info=error)
    return sentence(f"Could not {action} because of a bug in the editor ({type(error).__name__}); "
                    "the log has the details and the motion is as it was")


def readable_session_error(text: str) -> str:
    """A session's error message (Snapshot.error) as a sentence; its internal errors as a bug report."""
    if text.startswith("internal error in "):
        log.error("%s", text)
        where = text[len("internal error in "):].split(":", 1)[0]
        return sentence(f"Something went wrong in {where}; the log has the details and the motion is as it was")
    return sentence(text)


@dataclass
class Message:
    level: str  # "error" | "info"
    text: str
    at: float = field(default_factory=time.monotonic)


class Messages:
    """Dismissable messages (at most LIMIT); each goes away after its level's seconds."""

    SECONDS = {"error": 9.0, "info": 5.0}
    LIMIT = 4

    def __init__(self) -> None:
        self.items: list[Message] = []

    def error(self, text: str) -> None:
        log.warning("%s", text)
        self._add("error", text)

    def info(self, text: str) -> None:
        self._add("info", text)

    def _add(self, level: str, text: str) -> None:
        text = sentence(text)
        self.items = [m for m in self.items if m.text != text]  # a repeat moves to the end, fresh
        self.items.append(Message(level, text))
        del self.items[:-self.LIMIT]

    def dismiss(self, index: int) -> None:
        if 0 <= index < len(self.items):
            del self.items[index]

    def expire(self, now: float | None = None, hold: bool = False) -> None:
        """Drop the messages older than their level's seconds (none while `hold`: the mouse is on them)."""
        now = time.monotonic() if now is None else now
        if hold:
            self.items = [Message(m.level, m.text, max(m.at, now - 1.0)) for m in self.items]
            return
        self.items = [m for m in self.items if now - m.at < self.SECONDS[m.level]]

    @property
    def errors(self) -> list[str]:
        return [m.text for m in self.items if m.level == "error"]
