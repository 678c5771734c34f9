"""Dear ImGui draw data -> any moderngl framebuffer (a window's or an offscreen one).

One renderer for both surfaces, written against moderngl so the editor needs no PyOpenGL.
It honours ImGui 1.92's renderer-side textures (the font atlas grows and is updated on demand)
and draws user textures (the 3D viewport) registered with `register`.
"""

from __future__ import annotations

import ctypes
import math
import zlib
from dataclasses import dataclass

import moderngl
import numpy as np
from imgui_bundle import imgui

_VS = """
#version 330
uniform mat4 u_proj;
in vec2 in_pos;
in vec2 in_uv;
in vec4 in_col;
out vec2 v_uv;
out vec4 v_col;
void main() {
    v_uv = in_uv;
    v_col = in_col;
    gl_Position = u_proj * vec4(in_pos, 0.0, 1.0);
}
"""

_FS = """
#version 330
uniform sampler2D u_tex;
in vec2 v_uv;
in vec4 v_col;
out vec4 f_col;
void main() {
    f_col = v_col * texture(u_tex, v_uv);
}
"""


Rect = tuple[int, int, int, int]  # x, y, width, height in framebuffer pixels, top-left origin


@dataclass(frozen=True, eq=False)
class DrawList:
    """One ImGui draw list as plain data: vertex bytes, indices, and its commands with clip
    rectangles already in framebuffer pixels (x1, y1, x2, y2), texture id, index count, offset."""

    vertices: bytes
    indices: np.ndarray  # (N,) uint32
    commands: tuple[tuple[tuple[int, int, int, int], int, int, int], ...]

    @property
    def vertex_count(self) -> int:
        return len(self.vertices) // imgui.VERTEX_SIZE

    @property
    def index_count(self) -> int:
        return len(self.indices)

    @staticmethod
    def grab(cmds: imgui.ImDrawList, origin: tuple[float, float], scale: tuple[float, float],
             size: tuple[int, int]) -> DrawList:
        vtx = ctypes.string_at(cmds.vtx_buffer.data_address(), cmds.vtx_buffer.size() * imgui.VERTEX_SIZE)
        raw = ctypes.string_at(cmds.idx_buffer.data_address(), cmds.idx_buffer.size() * imgui.INDEX_SIZE)
        idx = np.frombuffer(raw, dtype=np.uint32 if imgui.INDEX_SIZE == 4 else np.uint16).astype(np.uint32)
        out = []
        for c in cmds.cmd_buffer:
            r = c.clip_rect
            clip = (max(int((r.x - origin[0]) * scale[0]), 0), max(int((r.y - origin[1]) * scale[1]), 0),
                    min(int(math.ceil((r.z - origin[0]) * scale[0])), size[0]),
                    min(int(math.ceil((r.w - origin[1]) * scale[1])), size[1]))
            out.append((clip, int(c.get_tex_id()), int(c.elem_count), int(c.idx_offset)))
        return DrawList(vtx, idx, tuple(out))

    def digest(self, versions: dict[int, int]) -> int:
        """A checksum of everything drawn, including the content version of user textures it shows."""
        shown = tuple(versions.get(c[1], 0) for c in self.commands)
        return zlib.crc32(repr((self.commands, shown)).encode(), zlib.crc32(self.indices.tobytes(),
                                                                            zlib.crc32(self.vertices)))

    def bounds(self) -> Rect | None:
        """The union of the commands' clip rectangles (nothing outside it is drawn), or None."""
        boxes = [c[0] for c in self.commands if c[2] > 0 and c[0][2] > c[0][0] and c[0][3] > c[0][1]]
        if not boxes:
            return None
        x1, y1 = min(b[0] for b in boxes), min(b[1] for b in boxes)
        x2, y2 = max(b[2] for b in boxes), max(b[3] for b in boxes)
        return x1, y1, x2 - x1, y2 - y1


def _ortho(x: float, y: float, w: float, h: float) -> np.ndarray:
    """The projection of ImGui's display rectangle onto clip space (column-major for GL)."""
    left, right, top, bottom = x, x + w, y, y + h
    m = np.array([
        [2.0 / (right - left), 0.0, 0.0, (right + left) / (left - right)],
        [0.0, 2.0 / (top - bottom), 0.0, (top + bottom) / (bottom - top)],
        [0.0, 0.0, -1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ], dtype=np.float32)
    return np.ascontiguousarray(m.T)


class ImGuiRenderer:
    """Renders the current ImGui context's draw data with `ctx`. Create it after the ImGui context.

    Textures are keyed by their GL name (`texture.glo`), which is what ImGui stores as ImTextureID.
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.prog = ctx.program(vertex_shader=_VS, fragment_shader=_FS)
        self.vbo = ctx.buffer(reserve=1 << 16, dynamic=True)
        self.ibo = ctx.buffer(reserve=1 << 16, dynamic=True)
        self.vao = self._vao()
        self.textures: dict[int, moderngl.Texture] = {}
        self._atlas: dict[int, moderngl.Texture] = {}  # ImGui-managed textures, by ImTextureData.unique_id
        self._atlas_ids: set[int] = set()
        self.versions: dict[int, int] = {}  # content version of each user texture
        io = imgui.get_io()
        io.backend_flags |= imgui.BackendFlags_.renderer_has_textures.value
        pio = imgui.get_platform_io()
        pio.renderer_texture_max_width = pio.renderer_texture_max_height = ctx.info["GL_MAX_TEXTURE_SIZE"]

    def _vao(self) -> moderngl.VertexArray:
        assert imgui.VERTEX_SIZE == 20 and imgui.INDEX_SIZE in (2, 4)
        return self.ctx.vertex_array(self.prog, [(self.vbo, "2f 2f 4f1", "in_pos", "in_uv", "in_col")],
                                     index_buffer=self.ibo, index_element_size=4)  # rebased to 32 bits

    def register(self, texture: moderngl.Texture) -> int:
        """Make `texture` drawable with imgui.image(ImTextureRef(id), ...); returns the id. Call
        `touch(id)` whenever its content changes, so the canvas redraws where it is shown."""
        self.textures[texture.glo] = texture
        return texture.glo

    def touch(self, tex_id: int) -> None:
        self.versions[tex_id] = self.versions.get(tex_id, 0) + 1

    # ---- ImGui-managed textures (font atlas) -------------------------------------------------

    def _update_textures(self) -> None:
        for tex in imgui.get_platform_io().textures:
            if tex.status == imgui.ImTextureStatus.want_create:
                self._create(tex)
            elif tex.status == imgui.ImTextureStatus.want_updates:
                self._update(tex)
            elif tex.status == imgui.ImTextureStatus.want_destroy:
                self._destroy(tex)

    def _create(self, tex: imgui.ImTextureData) -> None:
        assert tex.format == imgui.ImTextureFormat.rgba32, "the backend asks ImGui for RGBA32 textures"
        t = self.ctx.texture((tex.width, tex.height), 4, bytes(tex.get_pixels_array()))
        t.filter = (moderngl.NEAREST, moderngl.NEAREST)  # glyphs are 1:1 and pixel-snapped (app.theme)
        t.repeat_x = t.repeat_y = False
        self._atlas[tex.unique_id] = t
        self._atlas_ids.add(t.glo)
        self.textures[t.glo] = t
        tex.set_tex_id(t.glo)
        tex.status = imgui.ImTextureStatus.ok

    def _update(self, tex: imgui.ImTextureData) -> None:
        t = self._atlas[tex.unique_id]
        pixels = np.asarray(tex.get_pixels_array()).reshape(tex.height, tex.width, 4)
        for r in tex.updates:
            block = np.ascontiguousarray(pixels[r.y:r.y + r.h, r.x:r.x + r.w])
            t.write(block.tobytes(), viewport=(r.x, r.y, r.w, r.h))
        self.touch(t.glo)  # glyphs changed: what shows them must be redrawn
        tex.status = imgui.ImTextureStatus.ok

    def _destroy(self, tex: imgui.ImTextureData) -> None:
        t = self._atlas.pop(tex.unique_id, None)
        if t is not None:
            self.textures.pop(t.glo, None)
            self._atlas_ids.discard(t.glo)
            t.release()
        tex.set_tex_id(0)
        tex.status = imgui.ImTextureStatus.destroyed

    # ---- drawing -----------------------------------------------------------------------------

    def begin(self) -> None:
        """Before reading a frame's draw data: create / update the textures ImGui asked for."""
        self._update_textures()

    def draw(self, lists: list[DrawList], framebuffer: moderngl.Framebuffer, size: tuple[int, int],
             rects: list[Rect], clear: tuple[float, float, float, float],
             display: tuple[float, float, float, float] | None = None) -> None:
        """Clear `rects` (framebuffer pixels, top-left origin) of `framebuffer` and draw `lists` into them.

        display: ImGui's display rectangle (x, y, w, h) in its own (logical) coordinates, which
        fill the framebuffer's `size` pixels (default: the same numbers). Everything outside the
        rectangles is left alone, so a persistent framebuffer only pays for what changed
        (app.canvas decides which rectangles those are).
        """
        ctx = self.ctx
        display = display or (0.0, 0.0, float(size[0]), float(size[1]))
        self._filter(size[0] != round(display[2]))
        framebuffer.viewport = (0, 0, *size)
        framebuffer.color_mask, framebuffer.depth_mask = (True, True, True, True), False
        framebuffer.use()
        self.prog["u_proj"].write(_ortho(*display).tobytes())
        self.prog["u_tex"].value = 0
        self._upload(lists)
        ctx.enable_only(moderngl.NOTHING)
        ctx.blend_equation = moderngl.FUNC_ADD
        ctx.blend_func = (moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA, moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA)
        for rect in rects:
            x, y, w, h = rect
            ctx.scissor = None
            framebuffer.clear(*clear, viewport=(x, size[1] - y - h, w, h))
            first = 0
            for dl in lists:
                self._draw_commands(dl, first, rect, size[1])
                first += dl.index_count
        ctx.scissor = None
        ctx.disable(moderngl.BLEND)
        framebuffer.depth_mask = True

    def _filter(self, scaled: bool) -> None:
        """NEAREST for glyphs drawn 1:1 (crisp and cheap), LINEAR when a framebuffer scale magnifies them."""
        mode = moderngl.LINEAR if scaled else moderngl.NEAREST
        for t in self._atlas.values():
            if t.filter[0] != mode:
                t.filter = (mode, mode)

    def _upload(self, lists: list[DrawList]) -> None:
        """All draw lists in one vertex and one index buffer (indices rebased), written once per
        frame: rewriting a buffer between draws would make the driver wait for the earlier draws."""
        base, parts = 0, []
        for dl in lists:
            parts.append(dl.indices + np.uint32(base))
            base += dl.vertex_count
        vtx = b"".join(dl.vertices for dl in lists)
        idx = np.concatenate(parts).tobytes() if parts else b""
        self._ensure(max(len(vtx), 1), max(len(idx), 1))
        if vtx and idx:
            self.vbo.write(vtx)
            self.ibo.write(idx)

    def _draw_commands(self, dl: DrawList, first: int, rect: Rect, fb_h: int) -> None:
        """Draw one list's commands clipped to `rect`; its indices start at `first` in the index buffer."""
        rx, ry, rw, rh = rect
        for (x1, y1, x2, y2), tex_id, count, offset in dl.commands:
            x1, y1, x2, y2 = max(x1, rx), max(y1, ry), min(x2, rx + rw), min(y2, ry + rh)
            if x2 <= x1 or y2 <= y1 or count == 0:
                continue
            tex = self.textures.get(tex_id)
            if tex is None:
                continue  # a texture released meanwhile: skip rather than draw garbage
            tex.use(0)
            # user textures (the 3D view) are opaque: no blending, a software rasteriser's dearest cost
            if tex_id in self._atlas_ids:
                self.ctx.enable(moderngl.BLEND)
            else:
                self.ctx.disable(moderngl.BLEND)
            self.ctx.scissor = (x1, fb_h - y2, x2 - x1, y2 - y1)
            self.vao.render(moderngl.TRIANGLES, vertices=count, first=first + offset)

    def _ensure(self, vtx_bytes: int, idx_bytes: int) -> None:
        grow = False
        if self.vbo.size < vtx_bytes:
            self.vbo.orphan(2 * vtx_bytes)
            grow = True
        if self.ibo.size < idx_bytes:
            self.ibo.orphan(2 * idx_bytes)
            grow = True
        if grow:  # orphan keeps the buffer names, but re-create the VAO to be safe with drivers
            self.vao.release()
            self.vao = self._vao()

    def release(self) -> None:
        for t in self._atlas.values():
            t.release()
        self._atlas.clear()
        self.textures.clear()
        for obj in (self.vao, self.vbo, self.ibo, self.prog):
            obj.release()
        for tex in imgui.get_platform_io().textures:
            tex.set_tex_id(0)
            tex.status = imgui.ImTextureStatus.destroyed
