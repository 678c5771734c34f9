"""The Optimizer panel: DNO settings for the next edits, progress and live loss of the running
optimisation (ImPlot), cancel, and the objective error of the last one."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from imgui_bundle import imgui, implot

from app import theme
from app.panels.common import heading, record, steps_text, tip
from app.state import AppState


def draw(state: AppState) -> None:
    session = state.session
    if session is None:
        imgui.text_disabled("loading...")
        return
    status(state)
    loss_plot(state)
    settings(state)


def job_progress(state: AppState) -> tuple[float, str]:
    """The running job's (fraction done, "seed k/n  step s  objective  about t s left")."""
    snap = state.snap
    task = state.task_progress()
    obj = f"  {snap.objective_cm:.2f} cm" if snap.objective_cm is not None else ""
    if task is None:  # an edit: its share of the step budget
        cfg = state.session.settings.edit
        fraction = snap.progress if snap.progress is not None else min(1.0, snap.step / max(cfg.max_steps, 1))
        return fraction, f"step {snap.step}{obj}"
    k, n, done, left = task
    part = "window" if state.session.is_take else "seed"  # a take's refine runs its windows in turn
    seeds = f"{part} {k}/{n}  " if n > 1 else ""
    eta = f"  about {left:.0f} s left" if left is not None else ""
    return done, f"{seeds}step {snap.step}{obj}{eta}"


def status(state: AppState) -> None:
    snap = state.snap
    heading("Run")
    if snap is not None and snap.busy:
        fraction, text = job_progress(state)
        imgui.text_wrapped(snap.job)
        imgui.progress_bar(fraction, (-1, 0), text)
        record(state, "run progress")
        if imgui.button("Cancel", (-1, 0)):
            state.act("cancel", state.session.cancel)
        tip("Abandon the running optimisation (every seed of a task); the motion stays as committed [Esc]")
        return
    imgui.progress_bar(0.0, (-1, 0), "idle")
    r = state.result
    if r is not None:
        if r.objective_cm is not None:
            colour = theme.GOOD if r.objective_cm <= max(state.session.settings.edit.tol_cm, 0.5) else theme.ACCENT
            imgui.text_colored(imgui.ImVec4(*colour), f"{r.objective_cm:.2f} cm")
            imgui.same_line()
        imgui.text_wrapped(f"{r.job}: {steps_text(r.steps)}, {r.seconds:.1f} s")
        miss(state)


def miss(state: AppState) -> None:
    """Why the last edit ended above its tolerance (the entry's note), and what to do: undo, relax the
    other constraint of a conflict (half its weight), or continue a drag whose steps ran out."""
    entry = state.session.current_entry
    note = entry.info.get("note", "") if entry is not None else ""
    if not note:
        return
    imgui.text_colored(imgui.ImVec4(*theme.ACCENT), note)
    record(state, "run note")
    if imgui.button("Undo"):
        state.act("undo", state.session.undo)
    if state.session.is_take:  # the entry's constraints are in its window's frames: undo only
        return
    weaker = [c for c in entry.constraints if note.endswith(f" and {c.label}")]
    if weaker:
        imgui.same_line()
        if imgui.button("Relax"):
            state.act("relax", state.session.set_weight, weaker[0].id, weaker[0].weight / 2)
        tip(f"Halve the weight of {weaker[0].label}")
    drag = [c for c in entry.constraints if c.kind == "drag" and c.enabled]
    if note.startswith("steps ran out") and drag:
        imgui.same_line()
        c = drag[-1]
        if imgui.button("Continue"):
            state.act("continue", state.session.drag, c.get("joint"), c.get("frame"), c.get("to"), c.get("hold"))


LOSS_DECADES = 6.0  # the loss axis spans at most this many powers of ten below the largest loss
LOSS_FLOOR = 1e-9  # and never goes below this


def loss_limits(*series: np.ndarray) -> tuple[float, float]:
    """The log axis range (lo, hi) of loss curves: their finite positive values, at most
    LOSS_DECADES decades deep, never under LOSS_FLOOR (a step that reaches 0 must not
    stretch the axis to 1e-300), with a little room either side."""
    values = np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in series]) if series else np.zeros(0)
    values = values[np.isfinite(values) & (values > 0)]
    if values.size == 0:
        return LOSS_FLOOR, 1.0
    hi = float(values.max())
    lo = max(float(values.min()), hi * 10.0 ** -LOSS_DECADES, LOSS_FLOOR)
    if hi <= lo * 1.01:  # a flat curve: one decade around it
        lo, hi = lo / 10.0 ** 0.5, hi * 10.0 ** 0.5
    return lo / 1.3, hi * 1.3


def loss_plot(state: AppState) -> None:
    trace = state.loss
    if not trace.steps:
        return
    total = np.asarray(trace.total, dtype=np.float64)
    criterion = np.asarray(trace.criterion, dtype=np.float64)
    lo, hi = loss_limits(total, criterion)
    if implot.begin_plot("##loss", (-1, 150), implot.Flags_.no_mouse_text):
        implot.setup_axes("step", "loss", implot.AxisFlags_.auto_fit, 0)
        implot.setup_axis_scale(implot.ImAxis_.y1, implot.Scale_.log10)
        implot.setup_axis_limits(implot.ImAxis_.y1, lo, hi, implot.Cond_.always)
        xs = np.asarray(trace.steps, dtype=np.float64)
        for name, ys in (("total", total), ("criterion", criterion)):
            shown = np.where(np.isfinite(ys), ys, hi)  # a non-finite step drawn at the top, not lost
            implot.plot_line(name, xs, np.clip(shown, lo, hi))
        implot.end_plot()
    record(state, "loss plot")


@dataclass(frozen=True)
class Slider:
    """A settings slider: an int slider without `fmt`, a float one with it."""

    field: str  # the Settings / EditConfig field it sets through Session.configure
    label: str
    lo: float
    hi: float
    fmt: str = ""
    log: bool = False  # a logarithmic scale
    hint: str = ""

    def draw(self, value: float) -> tuple[bool, float]:
        if self.fmt:
            flags = imgui.SliderFlags_.always_clamp | (imgui.SliderFlags_.logarithmic if self.log else 0)
            changed, value = imgui.slider_float(self.label, value, self.lo, self.hi, self.fmt, flags)
        else:  # Ctrl+click typing is clamped too: the session never sees an out-of-range setting
            changed, value = imgui.slider_int(self.label, value, int(self.lo), int(self.hi), "%d",
                                              imgui.SliderFlags_.always_clamp)
        if self.hint:
            tip(self.hint)
        return changed, value


EDIT_SLIDERS = (
    Slider("max_steps", "Max steps", 1, 300,
           hint="Steps a drag gets per target (a moving target gives the run this many again)"),
    Slider("lr", "Learning rate", 0.005, 0.5, "%.3f", log=True),
    Slider("tol_cm", "Tolerance cm", 0.0, 10.0, "%.1f", hint="A run stops once the edited constraint is this close"),
    Slider("lambda_cont", "lambda cont", 0.0, 10.0, "%.3f",
           hint="Penalty on |z - z_start|: keeps the latent near where the edit started"),
    Slider("lambda_decorr", "lambda decorr", 0.0, 1e4, "%.0f", log=True,
           hint="Decorrelation of the noise latent (keeps z Gaussian-like)"),
    Slider("content_weight", "Content", 0.0, 10.0, "%.2f",
           hint="Weight of content preservation away from the edit (pose and root path)"),
)
WINDOW_SLIDER = Slider("window", "Window frames", 0, 60,
                       hint="Only latent frames this close to the edit change (0: the whole latent)")
DDIM_SLIDER = Slider("ddim_steps", "DDIM steps", 1, 20,
                     hint="The DDIM chain new motions are made with (generate, import). A latent keeps the chain "
                          "it was made with, so edits of the current motion keep its own.")


def settings(state: AppState) -> None:
    """Edit settings: they apply to edits issued from now on (session.configure)."""
    session = state.session
    cfg = session.settings.edit
    heading("Settings (next edits)")
    imgui.push_item_width(-110)
    changed = {}
    for slider in EDIT_SLIDERS:
        c, v = slider.draw(getattr(cfg, slider.field))
        if c:
            changed[slider.field] = v
    changed.update(solver_options(cfg))
    if changed:
        state.act("optimizer settings", session.configure, **changed)
    c, v = DDIM_SLIDER.draw(session.settings.ddim_steps)
    if c:
        state.act("DDIM steps", session.configure, ddim_steps=int(v))  # Settings validates the range
    student_option(state)
    imgui.pop_item_width()


STUDENT_HINT = ("New motions (generate, import) decode and optimise through the prior's distilled student of "
                "its sampler (its call, then one teacher call: the cost of 2 DDIM steps, far closer to the "
                "sampler's motion) instead of the DDIM chain. A latent keeps the decoding it was made with.")
NO_STUDENT_HINT = "This prior carries no distilled student (python -m dno.prior.distill --export writes one)"


def student_option(state: AppState) -> None:
    """The distilled student's checkbox (Settings.student), disabled when the prior has no student."""
    session = state.session
    available = session.rig.student
    imgui.begin_disabled(not available)
    c, v = imgui.checkbox("Distilled student", session.settings.student and available)
    imgui.end_disabled()
    record(state, "student checkbox")
    tip(STUDENT_HINT if available else NO_STUDENT_HINT)
    if c:
        state.act("student", session.configure, student=v)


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
        c, v = WINDOW_SLIDER.draw(cfg.window)
        if c:
            changed["window"] = v
    return changed
