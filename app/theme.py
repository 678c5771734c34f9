"""Fonts, colours and sizes of the editor (a dark theme in the spirit of Blender's)."""

from __future__ import annotations

from pathlib import Path

import imgui_bundle
from imgui_bundle import imgui

FONT_DIR = Path(imgui_bundle.__file__).resolve().parent / "assets" / "fonts"
FONT = FONT_DIR / "Roboto" / "Roboto-Regular.ttf"
MONO = FONT_DIR / "Inconsolata-Medium.ttf"
FONT_PX = 15.0
CLEAR = (0.11, 0.12, 0.14, 1.0)

# Colours shared by panels that draw their own widgets (timeline markers, console lines).
ACCENT = (1.0, 0.48, 0.10, 1.0)
GOOD = (0.2, 0.82, 0.48, 1.0)
BAD = (0.95, 0.33, 0.33, 1.0)
MUTED = (0.62, 0.66, 0.72, 1.0)
KIND_COLOURS = {  # constraint kinds on the timeline and in lists
    "drag": (1.0, 0.48, 0.10, 1.0),
    "pin": (0.9, 0.2, 0.29, 1.0),
    "path": (0.2, 0.82, 0.48, 1.0),
    "obstacle": (0.85, 0.33, 0.31, 1.0),
    "keyframe": (1.0, 0.82, 0.25, 1.0),
}

_fonts: dict[str, imgui.ImFont] = {}


def mono() -> imgui.ImFont | None:
    return _fonts.get("mono")


def apply(dpi_scale: float = 1.0) -> None:
    """Load the fonts and set the style of the current ImGui context."""
    io = imgui.get_io()
    _fonts.clear()
    # glyphs 1:1 on whole pixels, so the atlas samples NEAREST: a third of LINEAR's cost on llvmpipe
    cfg = imgui.ImFontConfig()
    cfg.oversample_h, cfg.oversample_v, cfg.pixel_snap_h = 1, 1, True
    for name, path in (("main", FONT), ("mono", MONO)):
        if path.exists():
            _fonts[name] = io.fonts.add_font_from_file_ttf(str(path), FONT_PX * dpi_scale, cfg)
    io.fonts.flags |= imgui.ImFontAtlasFlags_.no_baked_lines.value
    style = imgui.get_style()
    imgui.style_colors_dark(style)
    style.anti_aliased_lines_use_tex = False
    style.window_rounding = 3.0
    style.frame_rounding = 3.0
    style.grab_rounding = 3.0
    style.tab_rounding = 3.0
    style.window_border_size = 1.0
    style.frame_padding = (7.0, 4.0)
    style.item_spacing = (8.0, 6.0)
    style.window_padding = (9.0, 8.0)
    style.scrollbar_size = 13.0
    _colours(style)
    if dpi_scale != 1.0:
        style.scale_all_sizes(dpi_scale)


def _colours(style: imgui.Style) -> None:
    c = imgui.Col_
    table = {
        c.window_bg: (0.16, 0.17, 0.19, 1.0),
        c.child_bg: (0.14, 0.15, 0.17, 1.0),
        c.popup_bg: (0.13, 0.14, 0.16, 0.98),
        c.border: (0.08, 0.08, 0.09, 1.0),
        c.frame_bg: (0.23, 0.24, 0.27, 1.0),
        c.frame_bg_hovered: (0.29, 0.30, 0.34, 1.0),
        c.frame_bg_active: (0.33, 0.35, 0.40, 1.0),
        c.title_bg: (0.12, 0.13, 0.15, 1.0),
        c.title_bg_active: (0.14, 0.15, 0.18, 1.0),
        c.menu_bar_bg: (0.12, 0.13, 0.15, 1.0),
        c.header: (0.27, 0.36, 0.52, 0.8),
        c.header_hovered: (0.31, 0.42, 0.62, 0.9),
        c.header_active: (0.33, 0.46, 0.70, 1.0),
        c.button: (0.27, 0.28, 0.32, 1.0),
        c.button_hovered: (0.34, 0.36, 0.41, 1.0),
        c.button_active: (0.30, 0.44, 0.70, 1.0),
        c.check_mark: (1.0, 0.62, 0.25, 1.0),
        c.slider_grab: (0.55, 0.60, 0.70, 1.0),
        c.slider_grab_active: (1.0, 0.62, 0.25, 1.0),
        c.tab: (0.14, 0.15, 0.18, 1.0),
        c.tab_hovered: (0.31, 0.42, 0.62, 1.0),
        c.tab_selected: (0.22, 0.24, 0.29, 1.0),
        c.tab_dimmed: (0.13, 0.14, 0.16, 1.0),
        c.tab_dimmed_selected: (0.18, 0.19, 0.22, 1.0),
        c.docking_preview: (1.0, 0.55, 0.2, 0.5),
        c.plot_histogram: (1.0, 0.55, 0.2, 1.0),
        c.separator: (0.25, 0.26, 0.29, 1.0),
        c.text_selected_bg: (0.31, 0.42, 0.62, 0.6),
    }
    for col, value in table.items():
        style.set_color_(col, imgui.ImVec4(*value))
