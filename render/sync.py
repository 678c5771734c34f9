"""Waiting for GL work without holding Python's GIL.

moderngl keeps the GIL through every call, including the ones that wait for rendering to finish
(on llvmpipe the pixels are shaded by its own threads, and the calling thread waits for them in
the first call that needs the result). While the UI thread waits there, no other Python thread can
run, so the editing session's worker stalls for as long as the frame takes to rasterise. `finish()`
waits through ctypes instead, which releases the GIL for the call: the worker runs during the wait.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable

_finish: Callable[[], None] | None = None
_loaded = False


def _load() -> Callable[[], None] | None:
    for name in ("libGL.so.1", "libOpenGL.so.0", ctypes.util.find_library("GL")):
        if not name:
            continue
        try:
            fn = ctypes.CDLL(name).glFinish
        except (OSError, AttributeError):
            continue
        fn.restype, fn.argtypes = None, []
        return fn
    return None


def finish() -> bool:
    """glFinish on the current context with the GIL released; False (and nothing done) when no GL
    library with glFinish can be loaded."""
    global _finish, _loaded
    if not _loaded:
        _finish, _loaded = _load(), True
    if _finish is None:
        return False
    _finish()
    return True
