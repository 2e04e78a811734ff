"""The export formats, in one registry.

Each format is an :class:`ExportFormat`: a name (the ``--format`` value), what it
produces, the usual file name, and a renderer from a
:class:`~tuner.export.controller.Controller` to text. The command line's choices,
:func:`export_text` and the documentation's list come from :data:`FORMATS`; a new
format is one more entry here.
"""

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from tuner.export import c_header, control_module, python_module, ros2_yaml
from tuner.export.controller import controller
from tuner.export.results import Provenance
from tuner.schedule import GainSchedule
from tuner.settings import SimulationSettings

__all__ = ["FORMATS", "ExportFormat", "export_text"]


@dataclass(frozen=True)
class ExportFormat:
    """One export format.

    Attributes
    ----------
    name : str
        The ``--format`` value.
    description : str
        What it produces (one line).
    filename : str
        The usual output file name.
    render : callable
        ``render(description) -> str``: a :class:`~tuner.export.controller.Controller`
        for the PID's formats, a :class:`~tuner.relay_experiment.RelayExperiment`
        for the relay's (:mod:`tuner.export.relay_step`).
    """

    name: str
    description: str
    filename: str
    render: Callable[[Any], str]  # a Controller's or a RelayExperiment's renderer


FORMATS = MappingProxyType({f.name: f for f in (
    ExportFormat("c", "self-contained C99 header: tuner_pid_init / tuner_pid_step", "tuner_pid.h",
                 c_header.render),
    ExportFormat("python", "dependency-free Python module (MicroPython-friendly): PID().step",
                 "tuner_pid.py", python_module.render),
    ExportFormat("ros2", "ros2_control parameters for control_toolbox's PID (pid_controller)",
                 "tuner_pid.yaml", ros2_yaml.render),
    ExportFormat("control", "python-control systems (trapezoid or rectangle, linear): "
                 "controller(), plant(), closed_loop(), initial_state(u)", "tuner_pid_control.py",
                 control_module.render),
)})


def export_text(fmt: str, gains: Mapping[str, float],
                settings: SimulationSettings | Mapping[str, Any] | None = None, *,
                provenance: Provenance | None = None,
                schedule: GainSchedule | None = None) -> str:
    """The text of one export format.

    Parameters
    ----------
    fmt : str
        A name in :data:`FORMATS`.
    gains : mapping
        ``{"kp", "ki", "kd"}``.
    settings : SimulationSettings or mapping, optional
        The simulated loop (paper mode by default).
    provenance : Provenance, optional
    schedule : GainSchedule, optional
        Gains scheduled on the operating point (:func:`~tuner.export.controller.controller`).

    Returns
    -------
    str

    Examples
    --------
    >>> export_text("python", {"kp": 1.0, "ki": 0.0, "kd": 0.0}).startswith("# tuner_pid.py")
    True
    """
    if fmt not in FORMATS:
        raise ValueError(f"format: unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
    return FORMATS[fmt].render(controller(gains, settings, provenance, schedule))
