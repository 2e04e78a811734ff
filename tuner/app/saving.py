"""What the page's download buttons give: exports and a study config.

:func:`export_file` is ``tuner export --format FMT --kp .. --ki .. --kd ..`` with the
page's loop (its tuned scenario: plant, ``h``, rules, limit). :func:`config_file` is a
``study: tuning`` config that ``tuner run`` accepts and that reproduces the page: the
page's gains are its reference gains (results.json gives their metrics in both
scenarios), its objective is the page's (the IAE of the tuned scenario under the
page's constraints; the other response is a scenario of weight 0), its bounds the
sliders', and its engine the one of the page's last design, started from the gains.
"""

import re

import yaml

from tuner.app.compute import SCENARIOS
from tuner.defaults import GAINS
from tuner.errors import InputError

__all__ = ["PAGE_FORMATS", "config_file", "export_file"]

#: The export formats the page offers (keys of :data:`tuner.export.FORMATS`).
PAGE_FORMATS = ("c", "python", "ros2")


def export_file(fmt, setup, gains):
    """``(file name, text)`` of one export of ``gains`` in the page's loop.

    Examples
    --------
    >>> from tuner.app.compute import prepare
    >>> from tuner.app.forms import Problem
    >>> s = prepare(Problem({"tf": {"num": [1.0], "den": [1.0, 1.0]}}, "lag", structure="PI",
    ...                     horizon=20.0))
    >>> name, text = export_file("python", s, {"kp": 1.0, "ki": 0.5, "kd": 0.0})
    >>> name, text.startswith("# tuner_pid.py")
    ('tuner_pid.py', True)
    """
    from tuner.export import FORMATS, export_text

    if fmt not in PAGE_FORMATS:
        raise InputError(f"format: unknown {fmt!r}; expected one of {', '.join(PAGE_FORMATS)}")
    settings = setup.scenarios[setup.problem.criterion]
    try:
        text = export_text(fmt, {g: float(gains[g]) for g in GAINS}, settings)
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None
    return FORMATS[fmt].filename, text


def config_file(setup, gains, engine="auto"):
    """``(file name, YAML text)`` of the study config that reproduces the page.

    The config is validated (:class:`tuner.config.StudyConfig`) before it is returned.

    Examples
    --------
    >>> from tuner.app.compute import prepare
    >>> from tuner.app.forms import Problem
    >>> s = prepare(Problem({"tf": {"num": [1.0], "den": [1.0, 1.0]}}, "lag", structure="PI",
    ...                     horizon=20.0))
    >>> name, text = config_file(s, {"kp": 1.0, "ki": 0.5, "kd": 0.0})
    >>> name, "reference: {kp: 1.0, ki: 0.5, kd: 0.0}" in text
    ('app-lag.yaml', True)
    """
    from pydantic import ValidationError

    from tuner._schema import format_error
    from tuner.config import StudyConfig

    p = setup.problem
    base = setup.linear
    simulation = {"plant": p.plant, "h": base.h, "dt_kin": base.dt_kin, "horizon": base.horizon,
                  "integral": p.integral, "derivative": p.derivative}
    if p.w_max is not None:
        simulation["w_max"] = p.w_max
    order = sorted(SCENARIOS, key=lambda name: name != p.criterion)
    scenarios = [{"name": name, "weight": 1.0 if name == p.criterion else 0.0,
                  "settings": {"ref": SCENARIOS[name][0], "disturbance": SCENARIOS[name][1]}}
                 for name in order]
    constraints = {key: {side: float(value)} for key, side, value in (
        ("ms", "max", p.ms), ("phase_margin", "min", p.pm), ("gain_margin", "min", p.gm))
        if value is not None}
    held = [g for g in GAINS if g not in setup.free]
    bounds = {g: [float(v) for v in (setup.bounds[g] if g in setup.free
                                     else setup.map_bounds[g])] for g in GAINS}
    name = "app-" + re.sub(r"[^A-Za-z0-9_.-]+", "-", p.name).strip("-")
    doc = {"name": name, "seed": 0, "simulation": simulation, "scenarios": scenarios,
           "objective": {"weights": {"iae": 1.0}, "constraints": constraints},
           "bounds": bounds, "fixed": {g: 0.0 for g in held},
           "reference": {g: float(gains[g]) for g in GAINS}, "engines": [{"name": engine}]}
    try:
        cfg = StudyConfig.model_validate(doc)
        cfg.scenario_settings()
    except ValidationError as exc:
        raise InputError(f"save as config: {format_error(exc.errors()[0])}") from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"save as config: {exc}") from None
    head = [f"# saved by tuner app: {p.structure} for {p.name}; `tuner run {name}.yaml` "
            "reproduces the page",
            "# (the reference gains are the page's gains; the engine tunes again from them)"]
    if p.overshoot is not None:
        head.append(f"# the page's overshoot bound ({p.overshoot:g} %) has no config key "
                    "(objective.constraints takes frequency-domain metrics); results.json "
                    "gives the reference's overshoot")
    body = yaml.safe_dump(doc, default_flow_style=None, sort_keys=False, width=100)
    return f"{name}.yaml", "\n".join(head) + "\n" + body
