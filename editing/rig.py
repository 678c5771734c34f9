"""What the session tells its callers about the skeleton it edits, so that the GUI and scripts
never import dno/: joint names and parents, the frame rate, the longest motion the prior takes,
the label names it can generate, and whether it carries a one-call student."""

from __future__ import annotations

from dataclasses import dataclass

from dno.motion.skeleton import FPS, JOINT_NAMES, PARENTS


@dataclass(frozen=True)
class Rig:
    """The edited skeleton and its prior's limits, as plain values."""

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]  # parents[j] < j, -1 for the root
    fps: float  # frames per second of the shown motion (a take's: its file's own rate)
    max_frames: int  # the longest motion (frames) the prior decodes in one window
    contents: tuple[str, ...]  # content labels `Session.generate` accepts
    styles: tuple[str, ...]  # style labels
    edit_fps: int = FPS  # the rate the prior edits at (max_frames counts these frames)
    student: bool = False  # whether the prior carries a one-call student (Settings.student may be on)

    @property
    def joints(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        """The joint index of `name`; a ValueError that lists the names otherwise."""
        if name not in self.joint_names:
            raise ValueError(f"unknown joint {name!r}; the joints are: {', '.join(self.joint_names)}")
        return self.joint_names.index(name)


def rig_of(prior) -> Rig:
    """The Rig of a `dno.prior.prior.Prior`."""
    return Rig(tuple(JOINT_NAMES), tuple(int(p) for p in PARENTS), int(FPS), int(prior.model.cfg.max_frames),
               tuple(prior.content_names), tuple(prior.style_names), student=prior.student is not None)
