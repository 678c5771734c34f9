"""Dear ImGui draw data -> any moderngl framebuffer (a window's or an offscreen one).

One renderer for both surfaces, written against moderngl so the editor needs no PyOpenGL.
It honours ImGui 1.92's renderer-side textures (the font atlas grows and is updated on demand)
and draws user textures (the 3D viewport) registered with `register`.
"""

from __future__ import annotations

import ctypes
import zlib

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
        self._last_key: tuple | None = None
        io = imgui.get_io()
        io.backend_flags |= imgui.BackendFlags_.renderer_has_textures.value
        pio = imgui.get_platform_io()
        pio.renderer_texture_max_width = pio.renderer_texture_max_height = ctx.info["GL_MAX_TEXTURE_SIZE"]

    def _vao(self) -> moderngl.VertexArray:
        assert imgui.VERTEX_SIZE == 20 and imgui.INDEX_SIZE in (2, 4)
        return self.ctx.vertex_array(self.prog, [(self.vbo, "2f 2f 4f1", "in_pos", "in_uv", "in_col")],
                                     index_buffer=self.ibo, index_element_size=4)  # rebased to 32 bits

    def register(self, texture: moderngl.Texture) -> int:
        """Make `texture` drawable with imgui.image(ImTextureRef(id), ...); returns the id."""
        self.textures[texture.glo] = texture
        return texture.glo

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

    def render(self, draw_data: imgui.ImDrawData, framebuffer: moderngl.Framebuffer,
               clear: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0), extra: object = None) -> bool:
        """Clear `framebuffer` and draw `draw_data` (imgui.get_draw_data() after imgui.render()) on it.

        Skips both when the draw data, the framebuffer and `extra` (a key for the content of user
        textures) are all what they were last time, since the framebuffer already shows them;
        returns whether it drew.
        """
        self._update_textures()
        scale = draw_data.framebuffer_scale
        dx, dy = draw_data.display_pos
        dw, dh = draw_data.display_size
        fb_w, fb_h = int(dw * scale.x), int(dh * scale.y)
        if fb_w <= 0 or fb_h <= 0:
            return False
        lists = [self._grab(cmds) for cmds in draw_data.cmd_lists]
        key = (zlib.crc32(b"".join(v + i + c for v, i, c in lists)), framebuffer.glo, fb_w, fb_h, extra, clear)
        if key == self._last_key:
            return False
        self._last_key = key
        ctx = self.ctx
        framebuffer.viewport = (0, 0, fb_w, fb_h)
        framebuffer.color_mask, framebuffer.depth_mask = (True, True, True, True), True
        framebuffer.use()
        ctx.scissor = None
        framebuffer.clear(*clear)
        ctx.enable_only(moderngl.BLEND)
        ctx.blend_equation = moderngl.FUNC_ADD
        ctx.blend_func = (moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA, moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA)
        self.prog["u_proj"].write(_ortho(dx, dy, dw, dh).tobytes())
        self.prog["u_tex"].value = 0
        self._upload(lists)
        first = 0
        for cmds, (_, idx, _) in zip(draw_data.cmd_lists, lists, strict=True):
            self._draw_list(cmds, first, (dx, dy), (scale.x, scale.y), fb_h)
            first += len(idx) // imgui.INDEX_SIZE
        ctx.scissor = None
        ctx.disable(moderngl.BLEND)
        return True

    def invalidate(self) -> None:
        """Draw the next frame even if it looks unchanged (the framebuffer was overwritten)."""
        self._last_key = None

    @staticmethod
    def _grab(cmds: imgui.ImDrawList) -> tuple[bytes, bytes, bytes]:
        """The vertex and index bytes of a draw list, and a digest of its commands."""
        vtx = ctypes.string_at(cmds.vtx_buffer.data_address(), cmds.vtx_buffer.size() * imgui.VERTEX_SIZE)
        idx = ctypes.string_at(cmds.idx_buffer.data_address(), cmds.idx_buffer.size() * imgui.INDEX_SIZE)
        digest = repr([(c.clip_rect.x, c.clip_rect.y, c.clip_rect.z, c.clip_rect.w, c.get_tex_id(), c.elem_count,
                        c.idx_offset) for c in cmds.cmd_buffer]).encode()
        return vtx, idx, digest

    def _upload(self, lists: list[tuple[bytes, bytes, bytes]]) -> None:
        """All draw lists in one vertex and one index buffer (indices rebased), written once per
        frame: rewriting a buffer between draws would make the driver wait for the earlier draws."""
        dtype = np.uint32 if imgui.INDEX_SIZE == 4 else np.uint16
        base, parts = 0, []
        for vtx, idx, _ in lists:
            parts.append(np.frombuffer(idx, dtype=dtype).astype(np.uint32) + base)
            base += len(vtx) // imgui.VERTEX_SIZE
        vtx = b"".join(v for v, _, _ in lists)
        idx = np.concatenate(parts).tobytes() if parts else b""
        self._ensure(max(len(vtx), 1), max(len(idx), 1))
        if vtx and idx:
            self.vbo.write(vtx)
            self.ibo.write(idx)

    def _draw_list(self, cmds: imgui.ImDrawList, first: int, origin: tuple[float, float],
                   scale: tuple[float, float], fb_h: int) -> None:
        """Draw one list's commands; its indices start at `first` in the shared index buffer."""
        for cmd in cmds.cmd_buffer:
            if cmd.elem_count == 0:
                continue
            x1 = (cmd.clip_rect.x - origin[0]) * scale[0]
            y1 = (cmd.clip_rect.y - origin[1]) * scale[1]
            x2 = (cmd.clip_rect.z - origin[0]) * scale[0]
            y2 = (cmd.clip_rect.w - origin[1]) * scale[1]
            if x2 <= x1 or y2 <= y1:
                continue
            tex_id = cmd.get_tex_id()
            tex = self.textures.get(tex_id)
            if tex is None:
                continue  # a texture released meanwhile: skip rather than draw garbage
            tex.use(0)
            # User textures (the 3D viewport) are opaque: skip blending, which is what a software
            # rasteriser pays most for.
            if tex_id in self._atlas_ids:
                self.ctx.enable(moderngl.BLEND)
            else:
                self.ctx.disable(moderngl.BLEND)
            self.ctx.scissor = (int(x1), int(fb_h - y2), int(x2 - x1), int(y2 - y1))
            self.vao.render(moderngl.TRIANGLES, vertices=cmd.elem_count, first=first + cmd.idx_offset)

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
