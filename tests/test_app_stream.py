"""The viewport's render throttle while an optimisation streams (app.panels.viewport)."""

from __future__ import annotations

from types import SimpleNamespace

from app.panels import viewport
from app.panels.viewport import STREAM_INTERVAL_S, ViewportPanel


def _panel(key: tuple, rendered_at: float) -> SimpleNamespace:
    return SimpleNamespace(_key=key, _rendered_at=rendered_at)


def _state(busy: bool) -> SimpleNamespace:
    return SimpleNamespace(snap=SimpleNamespace(busy=busy))


def test_a_streamed_step_alone_waits_for_the_interval_and_anything_else_renders_at_once(monkeypatch):
    monkeypatch.setattr(viewport.time, "monotonic", lambda: 10.0)
    old = (((640, 360), 12, "camera"), 7)
    step = (((640, 360), 12, "camera"), 8)  # only the snapshot version moved
    scrub = (((640, 360), 13, "camera"), 8)  # and the frame
    recent = _panel(old, 10.0 - STREAM_INTERVAL_S / 2)
    assert ViewportPanel._stream_wait(recent, _state(True), step)
    assert not ViewportPanel._stream_wait(recent, _state(True), scrub)
    assert not ViewportPanel._stream_wait(recent, _state(False), step)  # the commit renders at once
    assert not ViewportPanel._stream_wait(_panel(old, 10.0 - 2 * STREAM_INTERVAL_S), _state(True), step)
    assert not ViewportPanel._stream_wait(_panel(None, 10.0), _state(True), step)
