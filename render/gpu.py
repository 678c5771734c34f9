"""Small GL building blocks: an instanced mesh with a growable instance buffer, and the MSAA
foreground buffer the renderer draws the character into."""

from __future__ import annotations

import moderngl
import numpy as np

from render.meshes import Mesh

Layout = tuple[str, list[str]]  # moderngl buffer format and attribute names


class InstancedMesh:
    """An indexed mesh drawn with per-instance rows; the VAO is rebuilt when the instance buffer grows.

    `programs` maps a name to a program that can draw this mesh (e.g. "colour", "depth").
    """

    def __init__(self, ctx: moderngl.Context, programs: dict[str, moderngl.Program], mesh: Mesh | np.ndarray,
                 mesh_layout: Layout, inst_layout: Layout) -> None:
        self.ctx, self.programs = ctx, programs
        self.mesh_layout, self.inst_layout = mesh_layout, inst_layout
        vertices, indices = mesh if isinstance(mesh, tuple) else (mesh, None)
        self.vbo = ctx.buffer(np.ascontiguousarray(vertices, dtype=np.float32).tobytes())
        self.ibo = None if indices is None else ctx.buffer(np.ascontiguousarray(indices, dtype=np.int32).tobytes())
        self.buffer: moderngl.Buffer | None = None
        self.vaos: dict[str, moderngl.VertexArray] = {}
        self.count = 0

    def upload(self, rows: np.ndarray) -> int:
        """Write the instance rows (N, floats) for the next draws; returns N."""
        data = np.ascontiguousarray(rows, dtype=np.float32).tobytes()
        self.count = len(rows)
        if self.count == 0:
            return 0
        if self.buffer is None or self.buffer.size < len(data):
            self._release_instances()
            self.buffer = self.ctx.buffer(reserve=max(len(data), 4096) * 2, dynamic=True)
            content = [(self.vbo, self.mesh_layout[0], *self.mesh_layout[1]),
                       (self.buffer, self.inst_layout[0], *self.inst_layout[1])]
            self.vaos = {name: self.ctx.vertex_array(prog, content, index_buffer=self.ibo, index_element_size=4,
                                                     skip_errors=True)
                         for name, prog in self.programs.items()}
        self.buffer.write(data)
        return self.count

    def draw(self, program: str = "colour") -> None:
        """Draw the uploaded instances with one of the programs."""
        if self.count:
            self.vaos[program].render(moderngl.TRIANGLES, instances=self.count)

    def _release_instances(self) -> None:
        for vao in self.vaos.values():
            vao.release()
        if self.buffer is not None:
            self.buffer.release()
        self.vaos, self.buffer = {}, None

    def release(self) -> None:
        self._release_instances()
        self.vbo.release()
        if self.ibo is not None:
            self.ibo.release()


class Foreground:
    """An MSAA colour + depth framebuffer whose samples the composite shader reads directly."""

    def __init__(self, ctx: moderngl.Context, size: tuple[int, int], samples: int) -> None:
        self.size, self.samples = size, samples
        self.colour = ctx.texture(size, 4, samples=samples)
        self.depth = ctx.depth_texture(size, samples=samples)
        self.framebuffer = ctx.framebuffer(color_attachments=[self.colour], depth_attachment=self.depth)

    def release(self) -> None:
        self.framebuffer.release()
        self.colour.release()
        self.depth.release()


class BackdropCache:
    """The sky-and-ground picture of the last camera: redrawn only when its key changes."""

    def __init__(self) -> None:
        self.key: object = None
        self.size: tuple[int, int] | None = None
        self._colour: moderngl.Renderbuffer | None = None
        self.framebuffer: moderngl.Framebuffer | None = None

    def target(self, ctx: moderngl.Context, size: tuple[int, int]) -> moderngl.Framebuffer:
        """The cache's framebuffer at `size` (recreated, and the key forgotten, if the size changed)."""
        if self.size != size:
            self.release()
            self._colour = ctx.renderbuffer(size, 4)
            self.framebuffer = ctx.framebuffer(color_attachments=[self._colour])
            self.size = size
        return self.framebuffer

    def release(self) -> None:
        if self.framebuffer is not None:
            self.framebuffer.release()
            self._colour.release()
        self.framebuffer = self._colour = self.size = self.key = None
