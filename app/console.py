"""The Python console behind the Console panel: input history, scrollback, and a namespace shared
with the session (`s`), so `s.drag("right_wrist", 40, (0.3, 1.6, 0.2))` moves the viewport.

Code runs on a console thread, one submission at a time, so `s.wait()` or a slow loop never
freezes the UI; the panel shows "running..." meanwhile. `print` in the namespace writes to the
scrollback (the process's stdout is left alone: other threads print there too).
"""

from __future__ import annotations

import ast
import codeop
import queue
import threading
import time
import traceback
from dataclasses import dataclass

import numpy as np

MAX_LINES = 2000
BANNER = ("DNO Studio console. s is the editing session (s.drag, s.pin, s.set_root_path, s.add_obstacle, "
          "s.generate, s.undo, s.redo, s.snapshot(), s.export_bvh ...); np is numpy; app is the editor state.")


@dataclass(frozen=True)
class Line:
    kind: str  # "input" | "output" | "error" | "result"
    text: str


class Console:
    """A line-oriented Python REPL. `submit(line)` returns at once; results appear in `lines`."""

    def __init__(self, namespace: dict | None = None) -> None:
        self.namespace: dict = {"np": np, "__name__": "__console__"}
        self.namespace.update(namespace or {})
        self.namespace["print"] = self._print
        self.lines: list[Line] = [Line("output", BANNER)]
        self.history: list[str] = []
        self.input = ""
        self._pending: list[str] = []  # lines of an unfinished block (after "for ...:")
        self._compile = codeop.CommandCompiler()
        self._jobs: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._queued = 0  # submissions not finished yet (under _lock)
        self._thread = threading.Thread(target=self._loop, name="dno-console", daemon=True)
        self._thread.start()

    @property
    def prompt(self) -> str:
        return "... " if self._pending else ">>> "

    def bind(self, **names) -> None:
        """Set names in the namespace (the session when it is (re)placed)."""
        self.namespace.update(names)

    def _add(self, kind: str, text: str) -> None:
        with self._lock:
            for part in str(text).rstrip("\n").split("\n"):
                self.lines.append(Line(kind, part))
            del self.lines[:-MAX_LINES]

    def _print(self, *args, sep: str = " ", end: str = "\n", **_ignored) -> None:
        self._add("output", sep.join(str(a) for a in args) + ("" if end == "\n" else end))

    def snapshot_lines(self) -> list[Line]:
        with self._lock:
            return list(self.lines)

    # --- input --------------------------------------------------------------------------------

    def submit(self, line: str) -> None:
        """Take one input line: run it (or the block it completes) on the console thread."""
        self._add("input", self.prompt + line)
        if line.strip():
            if not self.history or self.history[-1] != line:
                self.history.append(line)
        source = "\n".join(self._pending + [line])
        try:
            code = self._compile(source, "<console>", "single")
        except (SyntaxError, OverflowError, ValueError) as e:
            self._pending = []
            self._add("error", f"{type(e).__name__}: {e}")
            return
        if code is None:  # an unfinished block: keep reading
            self._pending.append(line)
            return
        self._pending = []
        with self._lock:
            self._queued += 1
        self._jobs.put(source)

    def recall(self, index_from_end: int) -> str:
        """The input `index_from_end` entries back (1 = the last one), "" past the ends."""
        if 1 <= index_from_end <= len(self.history):
            return self.history[-index_from_end]
        return ""

    def _loop(self) -> None:
        while True:
            source = self._jobs.get()
            self._run(source)
            with self._lock:
                self._queued -= 1

    @property
    def running(self) -> bool:
        """Code is queued or running."""
        return self._queued > 0

    def _run(self, source: str) -> None:
        """Evaluate an expression (showing its repr) or execute statements."""
        try:
            tree = ast.parse(source, "<console>", mode="exec")
            if len(tree.body) == 1 and isinstance(tree.body[0], ast.Expr):
                value = eval(compile(ast.Expression(tree.body[0].value), "<console>", "eval"), self.namespace)
                if value is not None:
                    self.namespace["_"] = value
                    self._add("result", repr(value))
            else:
                exec(compile(tree, "<console>", "exec"), self.namespace)
        except SystemExit:
            self._add("error", "the console does not exit the editor; use File > Quit")
        except BaseException as e:  # noqa: BLE001 — anything the user's code raises is shown, not fatal
            tb = traceback.format_exception(type(e), e, e.__traceback__)
            self._add("error", "".join(tb[1:]) if len(tb) > 1 else str(e))

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """For tests: block until queued code has run."""
        end = time.monotonic() + timeout
        while self.running and time.monotonic() < end:
            time.sleep(0.005)
        return not self.running

