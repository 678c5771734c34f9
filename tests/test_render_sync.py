"""render.sync.finish: the GIL-free wait for GL work."""

from __future__ import annotations

import numpy as np

from render import OffscreenTarget, create_headless_context, sync


def test_finish_finds_gl_and_waits_for_the_drawing_of_the_current_context():
    ctx = create_headless_context()
    target = OffscreenTarget(ctx, (64, 48))
    with ctx:
        target.framebuffer.use()
        ctx.clear(0.25, 0.5, 0.75, 1.0)
        assert sync.finish()  # a GL library with glFinish is there (the EGL context renders through it)
        rgb = np.frombuffer(target.framebuffer.read(components=3, alignment=1), np.uint8).reshape(48, 64, 3)
    np.testing.assert_allclose(rgb[0, 0], (64, 128, 191), atol=1)
    target.release()
    ctx.release()
