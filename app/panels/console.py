"""The Console panel: scrollback and an input line (Up/Down recall history) over app.console."""

from __future__ import annotations

from imgui_bundle import imgui

from app import theme
from app.console import Console
from app.panels.common import record

_COLOURS = {"input": (0.55, 0.75, 1.0, 1.0), "output": (0.88, 0.9, 0.93, 1.0), "result": (0.75, 0.95, 0.75, 1.0),
            "error": theme.BAD}


class ConsolePanel:
    def __init__(self, console: Console) -> None:
        self.console = console
        self._recall = 0  # how far back Up has gone in the history
        self._seen = 0
        self._submitted: str | None = None  # the line just run, still in the field (selected) until typing

    def _callback(self, data: imgui.InputTextCallbackData) -> int:
        if data.event_flag == imgui.InputTextFlags_.callback_always:
            if self._submitted is not None and data.buf == self._submitted:
                data.delete_chars(0, data.buf_text_len)  # nothing typed since Enter: empty the line
            self._submitted = None
        elif data.event_flag == imgui.InputTextFlags_.callback_history:
            up = data.event_key == imgui.Key.up_arrow
            self._recall = max(0, min(len(self.console.history), self._recall + (1 if up else -1)))
            text = self.console.recall(self._recall)
            data.delete_chars(0, data.buf_text_len)
            data.insert_chars(0, text)
        return 0

    def draw(self, state) -> None:
        c = self.console
        lines = c.snapshot_lines()
        footer = imgui.get_frame_height_with_spacing()
        imgui.begin_child("##scrollback", (0, -footer), imgui.ChildFlags_.borders)
        font = theme.mono()
        if font is not None:
            imgui.push_font(font, 0.0)
        imgui.push_text_wrap_pos(0.0)  # long lines wrap at the panel's edge
        for line in lines[-600:]:
            imgui.push_style_color(imgui.Col_.text, imgui.ImVec4(*_COLOURS.get(line.kind, theme.MUTED)))
            imgui.text_unformatted(line.text)
            imgui.pop_style_color()
        imgui.pop_text_wrap_pos()
        if font is not None:
            imgui.pop_font()
        if len(lines) != self._seen:
            imgui.set_scroll_here_y(1.0)
            self._seen = len(lines)
        imgui.end_child()
        imgui.text_disabled("running..." if c.running else c.prompt.strip())
        imgui.same_line()
        imgui.set_next_item_width(-1)
        flags = (imgui.InputTextFlags_.enter_returns_true | imgui.InputTextFlags_.callback_history
                 | imgui.InputTextFlags_.callback_always)
        # Enter keeps the line active (for this field only), so what is typed right after it goes to
        # the console and never to a shortcut; the callback then empties the line.
        io = imgui.get_io()
        keep, io.config_input_text_enter_keep_active = io.config_input_text_enter_keep_active, True
        entered, c.input = imgui.input_text("##console", c.input, flags, self._callback)
        io.config_input_text_enter_keep_active = keep
        record(state, "console input")
        if entered:
            c.submit(c.input)
            self._submitted, c.input, self._recall = c.input, "", 0
