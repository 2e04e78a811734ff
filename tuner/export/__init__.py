"""Take the tuned controller to the robot: exports that compute what the simulator computes.

tuner's metrics and stability margin hold for its controller *implementation*
(the integral and derivative rules with their start-up steps, the filter,
saturation and anti-windup), not for the gains alone. These exports carry that
implementation:

- :func:`c_source`: a self-contained C99 header (``tuner_pid_init``,
  ``tuner_pid_step``), for firmware such as an Arduino sketch;
- :func:`python_source`: a dependency-free Python module (``PID().step``),
  MicroPython-friendly;
- :func:`ros2_parameters`: ros2_control parameters for control_toolbox's generic
  PID, with the differences to tuner's controller named;
- :func:`relay_c_source`, :func:`relay_python_source`: the relay experiment's step
  (:mod:`tuner.export.relay_step`), for relay autotuning on the hardware;
- :func:`control_source`: a Python module of python-control systems (the
  controller's transfer function, the closed loop and its exact initial state),
  for the time-invariant rules; in Python :func:`to_control` (the controller's
  ``TransferFunction``), :func:`loop` (the closed loop as a ``StateSpace``, the
  Simpson rules' lifted over their period 2) and :func:`loop_start` (the initial
  state that reproduces the start-up steps).

The C and Python exports reproduce ``tuner simulate`` to 1e-12 relative when run
in the simulator's plant, the python-control loop to 1e-9 under
``control.forced_response`` (tested). :data:`FORMATS` is the registry the command
line ``tuner export`` uses; :func:`load_results` reads gains and settings from a
study's ``results.json``. See ``docs/export.md``.
"""

from tuner.export.c_header import c_source
from tuner.export.control_module import control_source
from tuner.export.controller import Controller, controller
from tuner.export.formats import FORMATS, ExportFormat, export_text
from tuner.export.margin import StabilityMargin, stability_margin
from tuner.export.network_module import network_c_source, network_python_source
from tuner.export.python_module import python_source
from tuner.export.relay_step import RELAY_FORMATS, relay_c_source, relay_python_source, relay_text
from tuner.export.results import ExportSource, Provenance, load_results
from tuner.export.ros2_yaml import ros2_parameters
from tuner.export.systems import LoopStart, loop, loop_start, sampled_plant, to_control

__all__ = [
    "FORMATS",
    "RELAY_FORMATS",
    "Controller",
    "ExportFormat",
    "ExportSource",
    "LoopStart",
    "Provenance",
    "StabilityMargin",
    "c_source",
    "control_source",
    "controller",
    "export_text",
    "load_results",
    "loop",
    "loop_start",
    "network_c_source",
    "network_python_source",
    "python_source",
    "relay_c_source",
    "relay_python_source",
    "relay_text",
    "ros2_parameters",
    "sampled_plant",
    "stability_margin",
    "to_control",
]
