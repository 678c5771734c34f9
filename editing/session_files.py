"""The session's file commands (a part of `editing.session.Session`): saving the project and
exporting the current motion, each queued after the commands before it."""

from __future__ import annotations

from pathlib import Path

from editing import files
from editing.motion import EditError


class FileCommands:
    """Saving and exporting for `Session` (it provides _submit, _store, _doc, _take, _take_edit, _rig_choice, prior)."""

    def save(self, path: str | Path | None = None) -> None:
        """Write the project file (atomically), after the commands queued before this call."""
        target = Path(path) if path is not None else self.project
        if target is None:
            raise EditError("the session has no project file yet; pass save(path)")
        if files.suffix(target) != ".dno":
            target = target.with_name(target.name + ".dno")
        self._submit("io", f"save {target.name}", lambda e: self._store.save(self._doc, target))

    def export_bvh(self, path: str | Path, unit: str = "m", rig: str | None = None) -> None:
        """Write the current motion as BVH (after the queued commands). rig "source" (a take's default):
        the take's own hierarchy, names, channel order, units and frame time with the edit applied on
        top of the capture; "t2m" (a clip's only one): the 22-joint skeleton at 20 fps in `unit`."""
        if self._rig_choice(rig) == "source":
            self._submit("io", "export bvh", lambda e: files.export_take(path, *self._take, *self._take_edit()))
            return
        self._submit("io", "export bvh",
                     lambda e: files.export_bvh(path, self._doc.current_motion(), self.prior.offsets, unit))

    def export_npy(self, path: str | Path, features: bool = False, rig: str | None = None) -> None:
        """Write the current motion's joints (F, 22, 3), or raw features (F, 263), as .npy; for a take
        with rig "source" (its default) every joint of its own rig (F, J, 3) metres at its native rate."""
        if self._rig_choice(rig, features) == "source":
            self._submit("io", "export npy", lambda e: files.export_take_npy(path, *self._take, *self._take_edit()))
            return
        self._submit("io", "export npy", lambda e: files.export_npy(path, self._doc.current_motion(), features))
