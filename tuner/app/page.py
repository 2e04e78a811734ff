"""The Bokeh document of one page session: controls, plots, metrics and their callbacks.

Each browser tab is a session with its own :class:`Page` (its problem, gains, views and
worker process); nothing is shared between sessions. Every callback runs on the
server's event loop: a gain move redraws from :func:`tuner.app.compute.evaluate` in one
held document change; engines and identification run in the session's
:class:`~tuner.app.worker.Worker`, polled every :data:`POLL_MS` milliseconds. Bad input
(a field, a pasted plant, an upload) becomes one line in the page's message bar; the
page keeps its last good state and the server writes nothing.
"""

import contextlib
import functools
import html
import logging
import time
from dataclasses import replace

import numpy as np

from tuner.app.compute import (METRICS, SCENARIOS, evaluate, prepare, stability_map,
                                violations)
from tuner.app.forms import (DERIVATIVES, INTEGRALS, PAGE_STRUCTURES, Problem, decode_upload,
                             number, parse_bounds, plant_mapping, read_log_upload)
from tuner.app.saving import PAGE_FORMATS, config_file, export_file
from tuner.app.sources import plant_text
from tuner.app.worker import Worker
from tuner.defaults import GAINS
from tuner.design import CRITERIA, STRUCTURES
from tuner.errors import InputError

__all__ = ["MAP_POINTS", "MS_RANGE", "POLL_MS", "Page", "metrics_html"]

#: Range of the robustness slider: the Ms target, from robust to fast.
MS_RANGE = (1.1, 2.0)
#: Milliseconds between two looks at the worker.
POLL_MS = 150
#: Points per axis of the stability map.
MAP_POINTS = 100
#: Slider positions per bound range.
_SLIDER_STEPS = 1000
#: |L| beyond this is left out of the Nyquist curve (it runs off every sensible view).
_CURVE_CLIP = 1e3
#: A y axis is kept while the curves fill this fraction of it; a new one is padded so.
_RANGE_KEEP, _RANGE_PAD = 0.3, 0.1
#: The columns of one design in the frame source; then the frame's columns.
_PER_DESIGN = ("setpoint", "load", "u_setpoint", "u_load", "re", "im", "mag", "phase")
_FRAME = (("t", "reference", "omega") + _PER_DESIGN + tuple(f"{c}_prev" for c in _PER_DESIGN)
          + tuple(f"mark_{c}" for c in ("re", "im", "omega", "mag", "phase"))
          + ("map_x", "map_y", "map_prev_x", "map_prev_y"))
_LOG = logging.getLogger(__name__)
_CURRENT, _PREVIOUS, _BAD = "#1f5fbf", "#9a9a9a", "#c00000"
_EXPORT_LABELS = {"c": "C", "python": "Python", "ros2": "ROS 2"}
# The metrics table and the engine line change on every move and progress report. A
# Div's new text makes BokehJS render it again and lay the whole page out anew (100 ms
# and more in a software-rendered Chromium); instead their HTML comes in a data source
# and goes straight into the Div's element, whose size is fixed.
_LIVE_JS = """
for (const [name, div] of Object.entries(divs)) {
    const view = Bokeh.index.find_one(div);
    const html = src.data[name][0];
    if (view == null || html === undefined || view.markup_el.__html === html) { continue; }
    view.markup_el.innerHTML = html;
    view.markup_el.__html = html;
}
document.dispatchEvent(new CustomEvent("tuner-drawn"));
"""
_DOWNLOAD_JS = """
const name = src.data.name[0];
if (!name) { return; }
const blob = new Blob([src.data.text[0]], {type: "text/plain"});
const a = document.createElement("a");
a.href = URL.createObjectURL(blob);
a.download = name;
document.body.appendChild(a);
a.click();
a.remove();
setTimeout(() => URL.revokeObjectURL(a.href), 60000);
"""


def _phase(loop):
    """The unwrapped phase of ``L`` in degrees."""
    return np.degrees(np.unwrap(np.angle(loop)))


def _decibels(loop):
    """``|L|`` in dB (``-inf`` where ``L = 0``)."""
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(loop))


def _fmt(value):
    if value is None:
        return "—"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "NO"
    return f"{value:.6g}"


def metrics_html(problem, view, previous, draws):
    """The metrics table: current and previous design, the bound, violations in red.

    Every value cell carries ``data-key`` and ``data-value`` (the full-precision value,
    ``repr``), the table ``data-draw`` (how many draws the page has made).

    Examples
    --------
    >>> from tuner.app.compute import View
    >>> p = Problem({"tf": {"num": [1.0], "den": [1.0, 1.0]}}, "lag", ms=1.4)
    >>> v = View({"kp": 1.0, "ki": 0.5, "kd": 0.0}, {}, None, None,
    ...          {"ms": 1.5, "stable": True})
    >>> text = metrics_html(p, v, None, 3)
    >>> 'data-key="ms" data-value="1.5" class="bad"' in text, 'data-draw="3"' in text
    (True, True)
    """
    bad = violations(problem, view.metrics)
    old = violations(problem, previous.metrics) if previous is not None else set()
    bounds = {"ms": ("<=", problem.ms), "phase_margin": (">=", problem.pm),
              "gain_margin": (">=", problem.gm), "setpoint.overshoot": ("<=", problem.overshoot)}
    gains = " ".join(f'<span data-gain="{g}" data-value="{view.gains[g]!r}">{g} = '
                     f'{view.gains[g]:.6g}</span>' for g in GAINS)
    rows = []
    for key, label, unit in METRICS:
        value = view.metrics.get(key)
        cls = ' class="bad"' if key in bad else ""
        shown = _fmt(value) + (f" {unit}" if unit and value is not None else "")
        cell = (f'<td data-key="{key}" data-value="{html.escape(repr(value))}"{cls}>'
                f"{html.escape(shown)}</td>")
        before = "" if previous is None else _fmt(previous.metrics.get(key))
        pcls = ' class="bad"' if key in old else ""
        side, limit = bounds.get(key, (None, None))
        bound = f"{side} {limit:g}" if limit is not None else ""
        rows.append(f"<tr><th>{html.escape(label)}</th>{cell}<td{pcls}>{before}</td>"
                    f"<td>{html.escape(bound)}</td></tr>")
    return (f'<style>table.m td, table.m th {{padding: 1px 6px; text-align: right;}} '
            f'table.m th {{text-align: left; font-weight: normal;}} '
            f'.bad {{color: {_BAD}; font-weight: bold;}}</style>'
            f'<div class="gains">{gains}</div>'
            f'<table class="m" data-draw="{draws}"><tr><th></th><th>current</th>'
            f'<th>previous</th><th>bound</th></tr>{"".join(rows)}</table>')


class Page:
    """One session's page (module docstring).

    Parameters
    ----------
    doc : bokeh.document.Document
    start : tuner.app.sources.Start
    """

    def __init__(self, doc, start):
        from bokeh.events import DocumentReady

        self.doc = doc
        self.start = start
        self.worker = Worker()
        self.setup = None
        self.plant = start.problem.plant if start.problem is not None else None
        self.plant_name = start.problem.name if start.problem is not None else start.name
        self.view = self.prev_view = self.base_view = None
        self.engine_of_design = start.engine
        self._moving = False
        self._quiet = False
        self._map_key = None
        self._job = None
        self._jobs = 0
        self._draws = 0
        self._drawn_prev = None
        self._ready = False
        self._build()
        doc.on_session_destroyed(lambda context: self.worker.close())
        doc.on_event(DocumentReady, self._guarded(self._on_ready))
        doc.add_periodic_callback(self._guarded(self._poll), POLL_MS)
        self._say(start.note)
        if start.problem is not None:
            self._guarded(self._apply)(start.problem, gains=start.gains,
                                       tune=start.gains is None)

    # -- building ---------------------------------------------------------------------

    def _build(self):
        from bokeh.layouts import column, row
        from bokeh.models import (Button, Checkbox, ColumnDataSource, CustomJS, Div, FileInput,
                                  Select, Slider, TextAreaInput, TextInput)

        from tuner.design import NOT_FOR_PLANTS
        from tuner.engines import ENGINES
        from tuner.identify import AUTO, MODELS

        s, p = self.start, self.start.problem or Problem({"tf": {"num": [1], "den": [1, 1]}},
                                                         "none")
        w = {}
        w["message"] = Div(name="message", width=1500, height=22, text="")
        entries = [(e.name, f"{e.name}: {e.title}") for e in s.entries]
        w["benchmark"] = Select(name="benchmark", title="benchmark plant", width=300,
                                options=entries + [("", "(pasted or loaded)")],
                                value=entries[0][0] if entries and s.gains is None else "")
        w["plant_text"] = TextAreaInput(name="plant_text", title="plant (tf, zpk or ss mapping)",
                                        value=s.text, rows=5, width=300)
        w["use_plant"] = Button(name="use_plant", label="Use this plant", width=140)
        w["model_file"] = FileInput(name="model_file", title="load a model.yaml",
                                    accept=".yaml,.yml", width=300)
        w["log_file"] = FileInput(name="log_file", title="identify from a log (CSV t,u,y)",
                                  accept=".csv,.txt", width=200)
        w["log_model"] = Select(name="log_model", title="model", value=AUTO,
                                options=list(MODELS + (AUTO,)), width=95)
        w["structure"] = Select(name="structure", title="structure", value=p.structure,
                                options=list(PAGE_STRUCTURES), width=95)
        w["criterion"] = Select(name="criterion", title="tune for", value=p.criterion,
                                options=list(CRITERIA), width=95)
        w["integral"] = Select(name="integral", title="integral", value=p.integral,
                               options=list(INTEGRALS), width=95)
        w["derivative"] = Select(name="derivative", title="derivative", value=p.derivative,
                                 options=list(DERIVATIVES), width=145)
        w["h"] = TextInput(name="h", title="h (s)", value=f"{p.h:g}" if s.problem else "",
                           width=95)
        w["horizon"] = TextInput(name="horizon", title="horizon (s)", placeholder="derived",
                                 value="" if p.horizon is None else f"{p.horizon:g}", width=95)
        w["w_max"] = TextInput(name="w_max", title="|u| limit", placeholder="none",
                               value="" if p.w_max is None else f"{p.w_max:g}", width=95)
        w["ms"] = Slider(name="ms", title="faster ← Ms target → more robust",
                         start=MS_RANGE[0], end=MS_RANGE[1], step=0.01, direction="rtl",
                         value=min(max(p.ms or 1.4, MS_RANGE[0]), MS_RANGE[1]), width=300)
        for key, title, value in (("pm", "PM ≥ (deg)", p.pm), ("gm", "GM ≥", p.gm),
                                  ("overshoot", "overshoot ≤ (%)", p.overshoot)):
            w[key] = TextInput(name=key, title=title, placeholder="none", width=95,
                               value="" if value is None else f"{value:g}")
        for g in GAINS:
            w[f"slider_{g}"] = Slider(name=f"slider_{g}", title=g, start=0.0, end=1.0,
                                      value=0.0, step=0.001, width=140, format="0[.]0000")
            w[f"value_{g}"] = TextInput(name=f"value_{g}", title="value", width=72)
            w[f"bounds_{g}"] = TextInput(name=f"bounds_{g}", title="bounds", width=92,
                                         placeholder="derived")
        engines = [e for e in ENGINES if e not in NOT_FOR_PLANTS]  # vrft needs a log
        w["engine"] = Select(name="engine", title="engine", value="auto", options=engines,
                             width=110)
        w["run"] = Button(name="run", label="Run", button_type="primary", width=80)
        w["cancel"] = Button(name="cancel", label="Cancel", width=80, disabled=True)
        w["status"] = Div(name="status", width=300, height=40, text="")
        for fmt in PAGE_FORMATS:
            w[f"export_{fmt}"] = Button(name=f"export_{fmt}", label=_EXPORT_LABELS[fmt],
                                        width=64)
        w["save_config"] = Button(name="save_config", label="save as config", width=110)
        w["map_x"] = Select(name="map_x", title="map x", value="kp", options=list(GAINS),
                            width=70)
        w["map_y"] = Select(name="map_y", title="map y", value="ki", options=list(GAINS),
                            width=70)
        # off by default: two more plots to paint on every move (docs/app.md, speed)
        w["bode"] = Checkbox(name="bode", label="Bode plot", active=False, width=100,
                             margin=(28, 5, 5, 12))
        w["metrics"] = Div(name="metrics", width=380, height=340, text="")
        for key, widget in w.items():
            widget.css_classes = [f"tuner-{key}"]  # the tests and benchmarks find them so
        self.w = w
        self.live = ColumnDataSource(name="live", data={"metrics": [""], "status": [""]})
        self.live.js_on_change("data", CustomJS(args={"src": self.live, "divs": {
            "metrics": w["metrics"], "status": w["status"]}}, code=_LIVE_JS))
        self.download = ColumnDataSource(name="download", data={"name": [], "text": []})
        self.download.js_on_change("data", CustomJS(args={"src": self.download},
                                                    code=_DOWNLOAD_JS))
        figures = self._figures()
        self._wire()

        def head(text):
            return Div(text=f"<b>{text}</b>", width=300, margin=(8, 5, 0, 5))

        gains = [row(w[f"slider_{g}"], w[f"value_{g}"], w[f"bounds_{g}"]) for g in GAINS]
        side = column(
            head("Plant"), w["benchmark"], w["plant_text"], w["use_plant"], w["model_file"],
            row(w["log_file"], w["log_model"]), row(w["structure"], w["criterion"]),
            row(w["integral"], w["derivative"]), row(w["h"], w["horizon"], w["w_max"]),
            head("Design"), w["ms"], row(w["pm"], w["gm"], w["overshoot"]), *gains,
            head("Engines"), row(w["engine"], w["run"], w["cancel"]), w["status"],
            head("Export"), row(*(w[f"export_{f}"] for f in PAGE_FORMATS)), w["save_config"])
        f = figures
        self.bode_box = column(f["bode_mag"], f["bode_phase"])
        self.bottom = row(column(row(w["map_x"], w["map_y"], w["bode"]), f["map"]))
        plots = column(row(f["setpoint"], f["load"]), row(f["control"], f["nyquist"]),
                       self.bottom)
        title = Div(text="<h2 style='margin:4px 0'>tuner: PID tuning</h2>", width=600)
        self.doc.title = "tuner app"
        self.doc.add_root(column(title, w["message"], row(side, plots, column(
            head("Metrics"), w["metrics"]))))
        for source in (self.live, self.download):  # referenced by no plot: roots of their own
            self.doc.add_root(source)

    def _figures(self):
        from bokeh.models import ColumnDataSource, Label, LinearColorMapper, Range1d, Span
        from bokeh.plotting import figure

        # every curve and point a move changes is a column of one source, padded with NaN
        # (not drawn) to the longest: a move is one message and one paint of each plot
        src = {"frame": ColumnDataSource(name="frame", data={k: [] for k in _FRAME}),
               "ms_circle": ColumnDataSource(name="ms_circle", data={"x": [-1.0], "y": [0.0],
                                                                     "r": [1 / 1.4]}),
               "map": ColumnDataSource(name="map", data={"image": [], "x": [], "y": [],
                                                         "dw": [], "dh": []})}
        self.src = src
        tools = "pan,wheel_zoom,box_zoom,reset,save"
        # explicit ranges, set by the server: auto-ranging in the browser would send every
        # new extent back to the server and delay the next move behind those messages
        self.ranges = {name: (Range1d(0, 1), Range1d(0, 1)) for name in
                       ("setpoint", "load", "control", "bode_mag")}
        self.ranges["bode_phase"] = (self.ranges["bode_mag"][0], Range1d(-360, 0))
        kw = {"width": 440, "height": 250, "tools": tools, "toolbar_location": "right"}

        def ranged(name):
            return {"x_range": self.ranges[name][0], "y_range": self.ranges[name][1]}

        f = {}
        f["setpoint"] = figure(title="set-point step: output", x_axis_label="t (s)",
                               **ranged("setpoint"), **kw)
        f["setpoint"].line("t", "reference", source=src["frame"], color="black",
                           line_dash="dashed", legend_label="set-point")
        f["load"] = figure(title="unit load step at the plant input: output",
                           x_axis_label="t (s)", **ranged("load"), **kw)
        f["control"] = figure(title="control signal u: set-point step (dark), load step (light)",
                              x_axis_label="t (s)", **ranged("control"), **kw)
        # one legend: every legend and tick label is measured again on each paint
        for name, fig, alpha in (("setpoint", "setpoint", 1.0), ("load", "load", 1.0),
                                 ("u_setpoint", "control", 1.0), ("u_load", "control", 0.45)):
            legend = {"legend_label": "previous"} if fig == "setpoint" else {}
            f[fig].line("t", f"{name}_prev", source=src["frame"], color=_PREVIOUS,
                        line_dash="dashed", line_width=1.5, line_alpha=alpha, **legend)
            legend = {"legend_label": "current"} if fig == "setpoint" else {}
            f[fig].line("t", name, source=src["frame"], color=_CURRENT, line_width=2,
                        line_alpha=alpha, **legend)
        f["setpoint"].legend.location = "bottom_right"
        f["setpoint"].legend.padding = 2
        self.limits = [Span(location=0.0, dimension="width", line_color=_BAD, line_dash="dotted",
                            line_width=1.5, visible=False) for _ in range(2)]
        for span in self.limits:
            f["control"].add_layout(span)
        f["nyquist"] = figure(title="Nyquist: L, the Ms target (red), the crossovers (orange)",
                              x_range=Range1d(-2.5, 1.0), y_range=Range1d(-2.0, 1.0),
                              x_axis_label="Re L", y_axis_label="Im L", **kw)
        t = np.linspace(0, 2 * np.pi, 200)
        f["nyquist"].line(np.cos(t), np.sin(t), color="#cccccc")
        f["nyquist"].circle(x="x", y="y", radius="r", source=src["ms_circle"], fill_alpha=0.08,
                            fill_color=_BAD, line_color=_BAD, line_dash="dashed")
        f["nyquist"].line("re_prev", "im_prev", source=src["frame"], color=_PREVIOUS,
                          line_dash="dashed")
        f["nyquist"].line("re", "im", source=src["frame"], color=_CURRENT, line_width=2)
        f["nyquist"].scatter([-1.0], [0.0], marker="cross", size=12, color="black")
        f["nyquist"].scatter("mark_re", "mark_im", source=src["frame"], size=8,
                             color="#e08000")
        f["bode_mag"] = figure(title="Bode: |L| (dB)", x_axis_type="log", width=440, height=170,
                               tools=tools, **ranged("bode_mag"))
        f["bode_phase"] = figure(title="arg L (deg)", x_axis_type="log", width=440, height=150,
                                 tools=tools, x_axis_label="ω (rad/s)", **ranged("bode_phase"))
        for key, fig in (("mag", "bode_mag"), ("phase", "bode_phase")):
            f[fig].line("omega", f"{key}_prev", source=src["frame"], color=_PREVIOUS,
                        line_dash="dashed")
            f[fig].line("omega", key, source=src["frame"], color=_CURRENT, line_width=2)
            f[fig].scatter("mark_omega", f"mark_{key}", source=src["frame"], size=7,
                           color="#e08000")
        f["bode_mag"].add_layout(Span(location=0.0, dimension="width", line_color="#999999"))
        f["bode_phase"].add_layout(Span(location=-180.0, dimension="width",
                                        line_color="#999999"))
        self.map_ranges = (Range1d(0, 1), Range1d(0, 1))
        f["map"] = figure(name="map_figure", title="stability map (exact; click to move there)",
                          x_range=self.map_ranges[0], y_range=self.map_ranges[1], width=370,
                          height=270, tools="tap,reset,save", x_axis_label="kp",
                          y_axis_label="ki")
        f["map"].image(image="image", x="x", y="y", dw="dw", dh="dh", source=src["map"],
                       color_mapper=LinearColorMapper(palette=["#f2c4c0", "#cfe8cf"], low=0,
                                                      high=1))
        f["map"].scatter("map_prev_x", "map_prev_y", source=src["frame"], marker="x", size=10,
                         color=_PREVIOUS, line_width=2)
        f["map"].scatter("map_x", "map_y", source=src["frame"], size=10, color=_CURRENT)
        # the held gain's value as a label: a new title would lay the page out again
        self.map_label = Label(x=6, y=6, x_units="screen", y_units="screen", text="",
                               text_font_size="11px", background_fill_color="white",
                               background_fill_alpha=0.7)
        f["map"].add_layout(self.map_label)
        for fig in f.values():
            for axis in fig.axis:
                axis.ticker.desired_num_ticks = 5
                axis.minor_tick_line_color = None
        self.fig = f
        return f

    def _wire(self):
        from bokeh.events import Tap

        w, g = self.w, self._guarded
        w["benchmark"].on_change("value", g(self._on_benchmark))
        w["use_plant"].on_click(g(self._on_use_plant))
        w["model_file"].on_change("value", g(self._on_model_file))
        w["log_file"].on_change("value", g(self._on_log_file))
        for key in ("structure", "criterion", "integral", "derivative", "h", "horizon", "pm",
                    "gm", "overshoot"):
            w[key].on_change("value", g(lambda attr, old, new: self._reapply(tune=True)))
        w["w_max"].on_change("value", g(lambda attr, old, new: self._reapply(tune=False)))
        w["ms"].on_change("value_throttled", g(lambda attr, old, new: self._reapply(tune=True)))
        for gain in GAINS:
            w[f"slider_{gain}"].on_change("value", g(self._on_slider(gain)))
            w[f"slider_{gain}"].on_change("value_throttled", g(lambda attr, old, new:
                                                                self._commit()))
            w[f"value_{gain}"].on_change("value", g(self._on_value(gain)))
            w[f"bounds_{gain}"].on_change("value", g(lambda attr, old, new:
                                                      self._reapply(tune=False)))
        w["run"].on_click(g(lambda: self._tune(w["engine"].value)))
        w["cancel"].on_click(g(self._on_cancel))
        for fmt in PAGE_FORMATS:
            w[f"export_{fmt}"].on_click(g(lambda fmt=fmt: self._on_export(fmt)))
        w["save_config"].on_click(g(self._on_save_config))
        for key in ("map_x", "map_y"):
            w[key].on_change("value", g(lambda attr, old, new: self._draw_map(force=True)))
        w["bode"].on_change("active", g(self._on_bode))
        self.fig["map"].on_event(Tap, g(self._on_tap))

    # -- plumbing ---------------------------------------------------------------------

    def _guarded(self, fn):
        """``fn`` as a callback: bad input goes to the message bar, anything else too
        (logged), and the page keeps serving. The wrapper keeps ``fn``'s signature, which
        Bokeh checks."""
        @functools.wraps(fn)
        def run(*args, **kwargs):
            if self._quiet:
                return None
            try:
                return fn(*args, **kwargs)
            except InputError as exc:
                self._say(str(exc).splitlines()[0], error=True)
            except (TypeError, ValueError) as exc:
                self._say(str(exc).splitlines()[0] if str(exc) else type(exc).__name__,
                          error=True)
            except Exception as exc:  # noqa: BLE001 - the page must keep serving
                _LOG.exception("tuner app callback failed")
                self._say(f"internal error: {type(exc).__name__}: {exc}", error=True)
            return None
        return run

    @contextlib.contextmanager
    def _silent(self):
        """Widget changes made by the page itself, not the user: no callbacks."""
        before = self._quiet
        self._quiet = True
        try:
            yield
        finally:
            self._quiet = before

    @contextlib.contextmanager
    def _held(self):
        self.doc.hold("combine")
        try:
            yield
        finally:
            self.doc.unhold()

    def _on_ready(self, event):
        self._ready = True

    def _live(self, **texts):
        """New HTML of the metrics table or the engine line (see ``_LIVE_JS``); until the
        browser has shown the page, the Divs' own text."""
        self.live.data.update({k: [v] for k, v in texts.items()})
        if not self._ready:
            for k, v in texts.items():
                self.w[k].text = v

    def _say(self, text, error=False):
        color = _BAD if error else "#336633"
        kind = "error" if error else "info"
        self.w["message"].text = (f'<div class="msg {kind}" style="color:{color};'
                                  f'min-height:1.2em">{html.escape(text)}</div>')

    # -- the problem ------------------------------------------------------------------

    def _read_problem(self):
        w = self.w
        if self.plant is None:
            raise InputError("plant: none yet; paste a mapping and press Use this plant")
        bounds = {}
        for g in GAINS:
            b = parse_bounds(f"{g} bounds", w[f"bounds_{g}"].value)
            if b is not None:
                bounds[g] = b
        held = STRUCTURES.get(w["structure"].value, ())
        return Problem(self.plant, self.plant_name, structure=w["structure"].value,
                       h=number("h", w["h"].value, positive=True),
                       integral=w["integral"].value, derivative=w["derivative"].value,
                       criterion=w["criterion"].value,
                       horizon=number("horizon", w["horizon"].value, optional=True,
                                      positive=True),
                       ms=float(w["ms"].value),
                       pm=number("PM", w["pm"].value, optional=True, positive=True),
                       gm=number("GM", w["gm"].value, optional=True, positive=True),
                       overshoot=number("overshoot", w["overshoot"].value, optional=True,
                                        positive=True),
                       w_max=number("|u| limit", w["w_max"].value, optional=True,
                                    positive=True),
                       bounds={g: b for g, b in bounds.items() if g not in held})

    def _reapply(self, tune):
        keep = self.view.gains if self.view is not None else None
        self._apply(self._read_problem(), gains=keep, tune=tune)

    def _apply(self, problem, gains=None, tune=True):
        """Prepare ``problem``, draw ``gains`` (default: its classical start) and, with
        ``tune``, start :func:`tuner.tune` for it in the worker."""
        setup = prepare(problem)
        same = (self.setup is not None and self.setup.problem.plant == problem.plant
                and self.setup.problem.h == problem.h)
        old = self.base_view.gains if same and self.base_view is not None else None
        self.setup = setup
        if tune:
            self._cancel_job()
        with self._silent():
            for g in GAINS:
                lo, hi = setup.bounds[g]
                held = g not in setup.free
                slider = self.w[f"slider_{g}"]
                slider.update(start=lo, end=hi if hi > lo else 1.0, disabled=held,
                              step=(hi - lo) / _SLIDER_STEPS if hi > lo else 0.001)
                self.w[f"value_{g}"].disabled = held
                self.w[f"bounds_{g}"].update(disabled=held,
                                             placeholder="" if held else f"{lo:.4g}:{hi:.4g}")
            self.w["horizon"].placeholder = f"derived: {setup.linear.horizon:g}"
            self._draw_setup()
        gains = self._inside(gains or setup.start)
        self.prev_view = None if old is None else evaluate(setup, self._inside(old))
        self.base_view = self.prev_view
        self._moving = False
        self._map_key = None
        self._draw(gains, commit=True)
        if tune:
            self._tune("auto")

    def _inside(self, gains):
        return {g: float(np.clip(gains.get(g, 0.0), *self.setup.bounds[g])) for g in GAINS}

    def _set_plant(self, mapping, name, h=None, horizon=None, text=None):
        self.plant, self.plant_name = mapping, name
        with self._silent():
            self.w["plant_text"].value = plant_text(mapping) if text is None else text
            if h is not None:
                self.w["h"].value = f"{h:g}"
            self.w["horizon"].value = "" if horizon is None else f"{horizon:g}"
            for g in GAINS:
                self.w[f"bounds_{g}"].value = ""
        self._reapply_fresh()

    def _reapply_fresh(self):
        self.base_view = None
        self._apply(self._read_problem(), tune=True)

    # -- plant callbacks --------------------------------------------------------------

    def _on_benchmark(self, attr, old, new):
        entry = next((e for e in self.start.entries if e.name == new), None)
        if entry is None:
            return
        self._set_plant(entry.plant, entry.name, h=entry.h, horizon=entry.horizon)
        self._say(f"plant {entry.name}: {entry.title}")

    def _on_use_plant(self):
        text = self.w["plant_text"].value
        mapping = plant_mapping(text)
        with self._silent():
            self.w["benchmark"].value = ""
        self._set_plant(mapping, "pasted", text=text)
        self._say("plant: the pasted mapping")

    def _on_model_file(self, attr, old, new):
        # the upload's file name arrives in the same message, after its content: read
        # both on the next tick
        if new:
            self.doc.add_next_tick_callback(self._guarded(self._read_model_file))

    def _read_model_file(self):
        from tuner.limits import MAX_YAML_BYTES

        name = self.w["model_file"].filename or "model.yaml"
        text = decode_upload(self.w["model_file"].value, name, MAX_YAML_BYTES)
        mapping = plant_mapping(text, name=name)
        with self._silent():
            self.w["benchmark"].value = ""
        self._set_plant(mapping, name.rsplit(".", 1)[0], text=text)
        self._say(f"plant from {name}")

    def _on_log_file(self, attr, old, new):
        if new:
            self.doc.add_next_tick_callback(self._guarded(self._read_log_file))

    def _read_log_file(self):
        name = self.w["log_file"].filename or "log.csv"
        log = read_log_upload(self.w["log_file"].value, name)
        model = self.w["log_model"].value
        self._submit("identify", {"t": np.asarray(log.t), "u": np.asarray(log.u),
                                  "y": np.asarray(log.y), "name": name, "model": model},
                     f"identifying {model} from {name}")

    # -- gains ------------------------------------------------------------------------

    def _on_slider(self, gain):
        def moved(attr, old, new):
            if self.view is not None:
                self._draw({**self.view.gains, gain: float(new)})
        return moved

    def _on_value(self, gain):
        def typed(attr, old, new):
            value = number(f"{gain} value", new)
            lo, hi = self.setup.bounds[gain]
            if not lo <= value <= hi:
                raise InputError(f"{gain} value: {value:g} is outside the bounds {lo:g}:{hi:g} "
                                 "(type wider bounds first)")
            self._draw({**self.view.gains, gain: value}, commit=True)
        return typed

    def _on_tap(self, event):
        x_axis, y_axis = self.w["map_x"].value, self.w["map_y"].value
        gains = dict(self.view.gains)
        for axis, value in ((x_axis, event.x), (y_axis, event.y)):
            if axis in self.setup.free:
                gains[axis] = value
        self._draw(self._inside(gains), commit=True)

    def _on_bode(self, attr, old, new):
        # in or out of the layout: a hidden plot would be laid out again on every paint
        self.bottom.children = self.bottom.children[:1] + ([self.bode_box] if new else [])

    def _commit(self):
        """The end of a change (a slider let go, a tune done): the drawn design becomes the
        one the next change is compared with."""
        self.base_view = self.view
        self._moving = False

    # -- drawing ----------------------------------------------------------------------

    def _draw(self, gains, commit=False):
        """Draw ``gains`` (the previous design is the one before the change began)."""
        view = evaluate(self.setup, gains)
        if not self._moving:
            self.prev_view = self.base_view
            self._moving = True
        self.view = view
        self._draws += 1
        with self._silent(), self._held():  # callbacks of held changes run at unhold
            columns = self._columns(view, "")
            if self.prev_view is not self._drawn_prev:
                columns.update(self._columns(self.prev_view, "_prev"))
                self._drawn_prev = self.prev_view
            self.src["frame"].data.update(columns)
            self._fit_ranges()
            for g in GAINS:
                self.w[f"slider_{g}"].value = view.gains[g]
                self.w[f"value_{g}"].value = f"{view.gains[g]:.6g}"
            self._draw_map()
            self._live(metrics=metrics_html(self.setup.problem, view, self.prev_view,
                                            self._draws))
        if commit:
            self._commit()

    def _columns(self, view, tail):
        """The frame's columns of one design (``tail``: ``""`` current, ``"_prev"``)."""
        size = len(self.src["frame"].data["t"])

        def pad(values):
            out = np.full(size, np.nan)
            values = np.asarray(values, dtype=float)
            out[:values.size] = values
            return out

        names = [f"{c}{tail}" for c in _PER_DESIGN] + ["map_prev_x", "map_prev_y"] * bool(tail)
        if view is None:
            return {k: pad([]) for k in names if k in _FRAME}
        sp, ld = view.runs["setpoint"], view.runs["load"]
        loop = np.where(np.abs(view.loop) < _CURVE_CLIP, view.loop, np.nan)
        x_axis, y_axis = self.w["map_x"].value, self.w["map_y"].value
        out = {f"setpoint{tail}": pad(sp.x), f"load{tail}": pad(ld.x),
               f"u_setpoint{tail}": pad(sp.w), f"u_load{tail}": pad(ld.w),
               f"re{tail}": pad(loop.real), f"im{tail}": pad(loop.imag),
               f"mag{tail}": pad(_decibels(view.loop)), f"phase{tail}": pad(_phase(view.loop))}
        point = "map_prev" if tail else "map"
        out[f"{point}_x"], out[f"{point}_y"] = pad([view.gains[x_axis]]), pad([view.gains[y_axis]])
        if not tail:
            marks = self._marks(view)
            out.update({f"mark_{k}": pad(v) for k, v in marks.items()})
        return out

    def _draw_setup(self):
        """What depends on the problem, not on the gains: the time and frequency grids, the
        set-point, the limits, the Ms circle, the x axes."""
        setup = self.setup
        p = setup.problem
        t = np.arange(setup.linear.steps + 1) * setup.linear.h
        size = max(t.size, setup.omega.size)
        frame = {k: np.full(size, np.nan) for k in _FRAME}
        frame["t"][:t.size] = t
        frame["reference"][:t.size] = SCENARIOS["setpoint"][0]
        frame["omega"][:setup.omega.size] = setup.omega
        self.src["frame"].data = frame
        for span, sign in zip(self.limits, (1.0, -1.0)):
            span.visible = p.w_max is not None
            span.location = sign * (p.w_max or 0.0)
        self.src["ms_circle"].data = {"x": [-1.0], "y": [0.0],
                                      "r": [1.0 / (p.ms or MS_RANGE[1])]}
        for name in ("setpoint", "load", "control"):
            self.ranges[name][0].update(start=0.0, end=float(t[-1]))
        self.ranges["bode_mag"][0].update(start=float(setup.omega[0]),
                                          end=float(setup.omega[-1]))
        self._drawn_prev = None

    def _fit_ranges(self):
        """The y axes around what is drawn (current and previous design), changed only when
        the curves leave them or fill less than :data:`_RANGE_KEEP` of them: new tick labels
        make BokehJS lay the plot out again (tens of milliseconds a plot)."""
        views = [v for v in (self.view, self.prev_view) if v is not None]
        p = self.setup.problem
        limits = [] if p.w_max is None else [p.w_max, -p.w_max]
        for name, values, extra in (
                ("setpoint", [v.runs["setpoint"].x for v in views], [0.0, 1.0]),
                ("load", [v.runs["load"].x for v in views], [0.0]),
                ("control", [np.r_[v.runs["setpoint"].w, v.runs["load"].w] for v in views],
                 [0.0] + limits),
                ("bode_mag", [_decibels(v.loop) for v in views], [0.0]),
                ("bode_phase", [_phase(v.loop) for v in views], [-180.0])):
            data = np.concatenate([np.ravel(a) for a in values] + [np.asarray(extra, float)])
            data = data[np.isfinite(data)]
            lo, hi = (float(data.min()), float(data.max())) if data.size else (0.0, 1.0)
            if name == "bode_mag":
                lo = max(lo, hi - 200.0)
            r = self.ranges[name][1]
            span = hi - lo
            if lo >= r.start and hi <= r.end and span >= _RANGE_KEEP * (r.end - r.start):
                continue
            pad = _RANGE_PAD * span or 1.0
            r.update(start=lo - pad, end=hi + pad)

    def _marks(self, view):
        """The gain and phase crossovers on the Nyquist and Bode plots: columns re, im,
        omega, mag, phase."""
        m = view.margins
        rows = []
        if m is not None:
            wc, w180 = m.crossover_frequency, m.phase_crossover_frequency
            if np.isfinite(wc):
                lc = self.setup.model.loop(np.array([view.gains[g] for g in GAINS]), [wc])[0, 0]
                rows.append((lc.real, lc.imag, wc, 0.0, m.phase_margin - 180.0))
            if np.isfinite(w180) and np.isfinite(m.gain_margin):
                near = np.interp(np.log(w180), np.log(self.setup.omega), _phase(view.loop))
                rows.append((-1.0 / m.gain_margin, 0.0, w180, -20 * np.log10(m.gain_margin),
                             -180.0 + 360.0 * np.round((near + 180.0) / 360.0)))
        columns = list(zip(*rows)) if rows else [()] * 5
        return dict(zip(("re", "im", "omega", "mag", "phase"), columns))

    def _draw_map(self, force=False):
        x_axis, y_axis = self.w["map_x"].value, self.w["map_y"].value
        if x_axis == y_axis:
            raise InputError(f"map: choose two different gains (both are {x_axis})")
        third = next(g for g in GAINS if g not in (x_axis, y_axis))
        key = (id(self.setup), x_axis, y_axis, self.view.gains[third])
        if key == self._map_key and not force:
            return
        self._map_key = key
        x, y, stable = stability_map(self.setup, x_axis, y_axis, self.view.gains, MAP_POINTS)
        dx, dy = x[1] - x[0], y[1] - y[0]
        self.src["map"].data = {"image": [stable.astype(np.uint8)], "x": [x[0] - dx / 2],
                                "y": [y[0] - dy / 2], "dw": [x[-1] - x[0] + dx],
                                "dh": [y[-1] - y[0] + dy]}
        self.map_ranges[0].update(start=x[0], end=x[-1])
        self.map_ranges[1].update(start=y[0], end=y[-1])
        fig = self.fig["map"]
        fig.xaxis.axis_label, fig.yaxis.axis_label = x_axis, y_axis
        self.map_label.text = f"{third} = {self.view.gains[third]:.4g}"
        if force:
            columns = self._columns(self.view, "")
            columns.update(self._columns(self.prev_view, "_prev"))
            self.src["frame"].data.update({k: v for k, v in columns.items()
                                           if k.startswith("map")})

    # -- jobs -------------------------------------------------------------------------

    def _status(self, state, text):
        """The engine line: ``state`` is running, done, note (done, not ok), failed or
        cancelled; ``data-job`` numbers the jobs of the session."""
        self._live(status=f'<span class="{state}" data-state="{state}" '
                          f'data-job="{self._jobs}">{html.escape(text)}</span>')

    def _tune(self, engine):
        if self.setup is None:
            raise InputError("plant: none yet; paste a mapping and press Use this plant")
        p = self.setup.problem
        payload = {**p.tune_arguments(), "engine": engine}
        bound = f", Ms ≤ {p.ms:g}" if p.ms is not None else ""
        self._submit("tune", payload, f"{engine}{bound}")

    def _submit(self, kind, payload, label):
        jid = self.worker.submit(kind, payload)
        self._jobs += 1
        self._job = (jid, kind, label, time.monotonic(), id(self.setup))
        self.w["cancel"].disabled = False
        self._status("running", f"{label}: starting")

    def _cancel_job(self):
        if self._job is not None:
            self.worker.cancel()
            self._job = None
            self.w["cancel"].disabled = True

    def _on_cancel(self):
        if self._job is None:
            return
        label = self._job[2]
        self._cancel_job()
        self._status("cancelled", f"{label}: cancelled")

    def _poll(self):
        for kind, jid, data in self.worker.poll():
            if self._job is None or jid != self._job[0]:
                continue
            _, job, label, started, setup_id = self._job
            seconds = time.monotonic() - started
            if kind == "progress":
                evaluations, best = data
                self._status("running", f"{label}: {evaluations} evaluations, best cost "
                                        f"{best:.6g} ({seconds:.1f} s)")
                continue
            self._job = None
            self.w["cancel"].disabled = True
            if kind == "error":
                self._status("failed", f"{label}: failed")
                self._say(data, error=True)
            elif kind == "cancelled":
                self._status("cancelled", f"{label}: cancelled")
            elif job == "tune":
                self._tuned(data, label, seconds, setup_id)
            else:
                self._identified(data)

    def _tuned(self, out, label, seconds, setup_id):
        if setup_id != id(self.setup):
            self._status("note", f"{label}: done for an earlier problem; not drawn")
            return
        g = out["gains"]
        bounds = {k: tuple(out["bounds"][k]) if k in out["bounds"] else v
                  for k, v in self.setup.bounds.items()}
        if bounds != self.setup.bounds and not self.setup.problem.bounds:
            # the design widened a bound it sat on: the sliders follow
            self.setup = replace(self.setup, bounds=bounds,
                                 map_bounds={k: bounds[k] if k in self.setup.free else v
                                             for k, v in self.setup.map_bounds.items()})
            with self._silent():
                for k in self.setup.free:
                    lo, hi = bounds[k]
                    self.w[f"slider_{k}"].update(start=lo, end=hi, step=(hi - lo) / _SLIDER_STEPS)
                    self.w[f"bounds_{k}"].placeholder = f"{lo:.4g}:{hi:.4g}"
            self._map_key = None
        self.engine_of_design = out["engine"]
        self.base_view = self.view
        self._moving = False
        self._draw(self._inside(g), commit=True)
        gains = ", ".join(f"{k} {g[k]:.5g}" for k in self.setup.free)
        self._status("done" if out["status"] == "ok" else "note",
                     f"{label}: {out['status']} — {gains}; IAE {out['iae']:.5g}, Ms "
                     f"{out['ms']:.4g} ({out['evaluations']} evaluations, {seconds:.1f} s)")
        if out["status"] != "ok":
            self._say(f"{out['engine']}: {out['message']}")

    def _identified(self, out):
        name = out["model"]
        with self._silent():
            self.w["benchmark"].value = ""
        self._set_plant(out["plant"], f"{name}-identified", h=out["dt"])
        self._say(f"plant: {name} identified from the log (fit {out['fit_percent']:.2f} %), "
                  f"h = the log's step {out['dt']:g} s")

    # -- downloads --------------------------------------------------------------------

    def _send(self, name, text):
        self.download.data = {"name": [name], "text": [text]}
        self._say(f"downloaded {name}")

    def _on_export(self, fmt):
        self._send(*export_file(fmt, self.setup, self.view.gains))

    def _on_save_config(self):
        self._send(*config_file(self.setup, self.view.gains, self.engine_of_design))
