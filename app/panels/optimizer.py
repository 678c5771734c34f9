"""The Optimizer panel: DNO settings for the next edits, progress and live loss of the running
optimisation (ImPlot), cancel, and the objective error of the last one."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
from imgui_bundle import imgui, implot

from app import theme
from app.panels.common import heading, tip
from app.state import AppState


def draw(state: AppState) -> None:
    session = state.session
    if session is None:
        imgui.text_disabled("loading...")
        return
    status(state)
    loss_plot(state)
    settings(state)


def status(state: AppState) -> None:
    snap = state.snap
    heading("Run")
    if snap is not None and snap.busy:
        cfg = state.session.settings.edit
        fraction = snap.progress if snap.progress is not None else min(1.0, snap.step / max(cfg.max_steps, 1))
        obj = f"  {snap.objective_cm:.2f} cm" if snap.objective_cm is not None else ""
        imgui.text_wrapped(snap.job)
        imgui.progress_bar(fraction, (-1, 0), f"step {snap.step}{obj}")
        if imgui.button("Cancel", (-1, 0)):
            state.act("cancel", state.session.cancel)
        tip("Abandon the running optimisation; the motion stays as committed [Esc]")
        return
    imgui.progress_bar(0.0, (-1, 0), "idle")
    r = state.result
    if r is not None:
        if r.objective_cm is not None:
            colour = theme.GOOD if r.objective_cm <= max(state.session.settings.edit.tol_cm, 0.5) else theme.ACCENT
            imgui.text_colored(imgui.ImVec4(*colour), f"{r.objective_cm:.2f} cm")
            imgui.same_line()
        imgui.text_wrapped(f"{r.job}: {r.steps} steps, {r.seconds:.1f} s")


def loss_plot(state: AppState) -> None:
    trace = state.loss
    if not trace.steps:
        return
    if implot.begin_plot("##loss", (-1, 150), implot.Flags_.no_mouse_text):
        implot.setup_axes("step", "loss", implot.AxisFlags_.auto_fit, implot.AxisFlags_.auto_fit)
        implot.setup_axis_scale(implot.ImAxis_.y1, implot.Scale_.log10)
        xs = np.asarray(trace.steps, dtype=np.float64)
        implot.plot_line("total", xs, np.maximum(np.asarray(trace.total, dtype=np.float64), 1e-9))
        implot.plot_line("criterion", xs, np.maximum(np.asarray(trace.criterion, dtype=np.float64), 1e-9))
        implot.end_plot()


def settings(state: AppState) -> None:
    """Edit settings: they apply to edits issued from now on (session.configure)."""
    session = state.session
    cfg = session.settings.edit
    heading("Settings (next edits)")
    imgui.push_item_width(-110)
    changed = {}
    c, v = imgui.slider_int("Max steps", cfg.max_steps, 1, 300)
    if c:
        changed["max_steps"] = v
    tip("Steps a drag gets per target (a moving target gives the run this many again)")
    c, v = imgui.slider_float("Learning rate", cfg.lr, 0.005, 0.5, "%.3f", imgui.SliderFlags_.logarithmic)
    if c:
        changed["lr"] = v
    c, v = imgui.slider_float("Tolerance cm", cfg.tol_cm, 0.0, 10.0, "%.1f")
    if c:
        changed["tol_cm"] = v
    tip("A run stops once the edited constraint is this close")
    c, v = imgui.slider_float("lambda cont", cfg.lambda_cont, 0.0, 10.0, "%.3f")
    if c:
        changed["lambda_cont"] = v
    tip("Penalty on |z - z_start|: keeps the latent near where the edit started")
    c, v = imgui.slider_float("lambda decorr", cfg.lambda_decorr, 0.0, 1e4, "%.0f", imgui.SliderFlags_.logarithmic)
    if c:
        changed["lambda_decorr"] = v
    tip("Decorrelation of the noise latent (keeps z Gaussian-like)")
    c, v = imgui.slider_float("Content", cfg.content_weight, 0.0, 10.0, "%.2f")
    if c:
        changed["content_weight"] = v
    tip("Weight of content preservation away from the edit (pose and root path)")
    changed.update(solver_options(cfg))
    if changed:
        state.act("optimizer settings", session.configure, **changed)
    c, v = imgui.slider_int("DDIM steps", session.settings.ddim_steps, 1, 20)
    if c:
        state.act("DDIM steps", _set_ddim_steps, state, v)
    tip("The DDIM chain new motions are made with (generate, import). A latent keeps the chain it was made "
        "with, so edits of the current motion keep its own.")
    imgui.pop_item_width()


SOLVERS = ("gauss-newton", "dno")


def solver_options(cfg) -> dict:
    """The solver and pelvis / window options, where this version of editing.EditConfig has them."""
    names = {f.name for f in fields(cfg)}
    changed = {}
    if "solver" in names:
        current = SOLVERS.index(cfg.solver) if cfg.solver in SOLVERS else 0
        c, i = imgui.combo("Solver", current, ["Gauss-Newton, then DNO", "DNO only"])
        if c:
            changed["solver"] = SOLVERS[i]
        tip("Point edits (drags, root paths) can start with latent Gauss-Newton steps, then DNO refines")
    if "hold_root" in names:
        c, v = imgui.checkbox("Hold the pelvis path", cfg.hold_root)
        if c:
            changed["hold_root"] = v
        tip("Joint drags, pins and keyframes keep the whole pelvis path (no walking off)")
    if "window" in names:
        c, v = imgui.slider_int("Window frames", cfg.window, 0, 60)
        if c:
            changed["window"] = v
        tip("Only latent frames this close to the edit change (0: the whole latent)")
    return changed


def _set_ddim_steps(state: AppState, steps: int) -> None:
    session = state.session
    session.settings = replace(session.settings, ddim_steps=int(steps))  # Settings validates the range
