"""The YAML forms of a network: its plant, its controllers and its signals, strictly
parsed (pydantic, unknown keys refused) and never evaluated as text.

A **linear plant** is a list of blocks joined by name, as python-control's
``interconnect`` joins them (``control.interconnect``):

.. code-block:: yaml

    plant:
      blocks:
        - {sum: [u, d], output: v}                        # v = u + d ("-y": minus)
        - {tf: {num: [3], den: [1, 2]}, input: v, output: y1}
        - {tf: {num: [10], den: [1, 3, 3, 1]}, input: y1, output: y2}
        - {ss: {A: [[-1]], B: [[1]], C: [[1]], D: [[0]]}, inputs: [a], outputs: [b]}
      inputs: [u, d]
      outputs: [y1, y2]

A **nonlinear plant** names Python functions by import path, ``"package.module:name"``
(imported, not evaluated): ``f(t, x, u, params) -> dx`` and optionally the output map
(:func:`tuner.nonlinear.nonlinear_plant`, compiled by numba where it can be):

.. code-block:: yaml

    plant:
      function: mypackage.pendulum:rhs
      output: mypackage.pendulum:out
      states: [angle, rate]
      inputs: [torque]
      outputs: [angle]
      params: [9.81, 0.1]

The built-in robot of the paper in the plane is ``plant: {robot: {r: 0.05, b: 0.1}}``.
"""

import dataclasses
import importlib
from collections.abc import Callable
from typing import Annotated, Literal, Optional, Union

from pydantic import Field, PositiveInt, model_validator

from tuner._schema import Finite, NonNegative, Positive, Strict
from tuner.defaults import TRACK_HALF_WIDTH, WHEEL_RADIUS
from tuner.network import ACTIONS, ANTI_WINDUP, Controller

__all__ = ["BlockSchema", "ControllerSchema", "FunctionPlantSchema", "LinearPlantSchema",
           "PlantSchema", "RobotPlantSchema", "load_function"]

_Names = Annotated[list[str], Field(min_length=1)]


class _TF(Strict):
    num: Annotated[list[Finite], Field(min_length=1)] = Field(description="Numerator, highest power first.")
    den: Annotated[list[Finite], Field(min_length=1)] = Field(description="Denominator, highest power first.")


class _SS(Strict):
    A: list[list[Finite]] = Field(description="State matrix, n x n.")
    B: list[list[Finite]] = Field(description="Input matrix, n x m.")
    C: list[list[Finite]] = Field(description="Output matrix, p x n.")
    D: list[list[Finite]] = Field(description="Feedthrough, p x m.")


class BlockSchema(Strict):
    """One block: a SISO transfer function, a state space or a summing junction."""

    tf: Optional[_TF] = Field(None, description="A SISO transfer function (with input and output).")
    ss: Optional[_SS] = Field(None, description="A state space (with inputs and outputs).")
    sum: Optional[_Names] = Field(None, description=(
        "A summing junction of these signals ('-name' subtracts), with output."))
    input: Optional[str] = Field(None, description="The tf block's input signal.")
    output: Optional[str] = Field(None, description="The tf or sum block's output signal.")
    inputs: Optional[_Names] = Field(None, description="The ss block's input signals.")
    outputs: Optional[_Names] = Field(None, description="The ss block's output signals.")

    @model_validator(mode="after")
    def _one_kind(self):
        kinds = [k for k in ("tf", "ss", "sum") if getattr(self, k) is not None]
        if len(kinds) != 1:
            raise ValueError(f"block: give exactly one of tf, ss, sum (got {kinds or 'none'})")
        need = {"tf": ("input", "output"), "ss": ("inputs", "outputs"), "sum": ("output",)}
        kind = kinds[0]
        for key in need[kind]:
            if getattr(self, key) is None:
                raise ValueError(f"{key}: required for a {kind} block")
        for key in ("input", "output", "inputs", "outputs"):
            if key not in need[kind] and getattr(self, key) is not None:
                raise ValueError(f"{key}: not a key of a {kind} block")
        return self

    def system(self, where):
        """The block as a python-control system with its signal names."""
        import control
        import numpy as np

        try:
            if self.tf is not None:
                return control.tf(self.tf.num, self.tf.den, inputs=self.input, outputs=self.output)
            if self.ss is not None:
                m = {k: np.array(getattr(self.ss, k), dtype=float).reshape(
                    len(getattr(self.ss, k)), -1) for k in ("A", "B", "C", "D")}
                return control.ss(m["A"], m["B"], m["C"], m["D"], inputs=self.inputs,
                                  outputs=self.outputs)
            return control.summing_junction(list(self.sum), self.output)
        except (ValueError, TypeError, control.ControlDimension) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(f"{where}: {first}") from None


class LinearPlantSchema(Strict):
    """A linear plant: blocks joined by signal name (python-control's interconnect)."""

    blocks: Annotated[list[BlockSchema], Field(min_length=1)] = Field(description="The blocks.")
    inputs: _Names = Field(description="The plant's inputs (signals no block outputs).")
    outputs: _Names = Field(description="The plant's outputs (any block's output).")

    def system(self):
        import warnings

        import control

        blocks = [b.system(f"plant.blocks[{i}]") for i, b in enumerate(self.blocks)]
        made = {name for b in self.blocks for name in ([b.output] if b.output else b.outputs)}
        for name in self.outputs:
            if name not in made:
                raise ValueError(f"plant.outputs: {name!r} is no block's output")
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # an unconnected signal is an error here
            try:
                return control.interconnect(blocks, inputs=list(self.inputs),
                                            outputs=list(self.outputs))
            except (ValueError, TypeError, UserWarning) as exc:
                first = str(exc).splitlines()[0]
                raise ValueError(f"plant.blocks: {first}") from None


def load_function(ref: str, where: str) -> Callable:
    """The function an import path ``"package.module:name"`` names (imported, never
    evaluated); errors are one line naming ``where``."""
    module, sep, name = str(ref).partition(":")
    if not sep or not module or not name.isidentifier():
        raise ValueError(f"{where}: expected 'package.module:function' (got {ref!r})")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"{where}: cannot import {module!r} ({exc})") from None
    fn = getattr(mod, name, None)
    if not callable(fn):
        raise ValueError(f"{where}: {module!r} has no function {name!r}")
    return fn


class FunctionPlantSchema(Strict):
    """A nonlinear plant ``f(t, x, u, params) -> dx`` named by import path."""

    function: str = Field(description="'package.module:name' of f(t, x, u, params) -> dx.")
    output: Optional[str] = Field(None, description=(
        "'package.module:name' of g(t, x, u, params) -> y; default the whole state."))
    states: _Names = Field(description="State names.")
    inputs: _Names = Field(description="Input names.")
    outputs: Optional[_Names] = Field(None, description="Output names (default the states).")
    params: list[Finite] = Field(default_factory=list, description="Parameters (one array).")
    x0: Optional[list[Finite]] = Field(None, description="Initial state (default zeros).")
    compile: bool = Field(True, description="Try numba (a failure warns and runs on numpy).")

    def system(self):
        from tuner.nonlinear import nonlinear_plant

        rhs = load_function(self.function, "plant.function")
        out = None if self.output is None else load_function(self.output, "plant.output")
        return nonlinear_plant(rhs, out, states=list(self.states), inputs=list(self.inputs),
                               outputs=None if self.outputs is None else list(self.outputs),
                               params=tuple(self.params), x0=self.x0, compile=self.compile)


class _Robot(Strict):
    r: Positive = Field(WHEEL_RADIUS, description="Wheel radius (m).")
    b: Positive = Field(TRACK_HALF_WIDTH, description="Half the wheel separation (m).")


class RobotPlantSchema(Strict):
    """The paper's robot in the plane (:func:`tuner.robot_plane.robot_plant`)."""

    robot: _Robot = Field(description="Its wheel radius and track-width parameter.")

    def system(self):
        from tuner.robot_plane import robot_plant

        return robot_plant(self.robot.r, self.robot.b)


PlantSchema = Union[LinearPlantSchema, FunctionPlantSchema, RobotPlantSchema]


#: Controller's own defaults (the schema's where it has the same key).
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Controller)}


class ControllerSchema(Strict):
    """One PID loop (:class:`tuner.network.Controller`)."""

    name: str = Field(description="Its name (an identifier); parameters read name.kp, ...")
    measures: str = Field(description="The plant output it measures.")
    setpoint: Union[str, Finite] = Field(0.0, description=(
        "A signal's name, another controller's name (a cascade) or a number."))
    drives: Union[None, str, dict[str, Finite]] = Field(None, description=(
        "A plant input, {input: coefficient} (mixing), or null (it sets other loops' "
        "set-points)."))
    kp: Finite = Field(0.0, description="Proportional gain (the start and fixed value).")
    ki: Finite = Field(0.0, description="Integral gain.")
    kd: Finite = Field(0.0, description="Derivative gain.")
    action: Literal[ACTIONS] = Field(_DEFAULTS["action"], description=(  # type: ignore[valid-type]
        "reverse: e = r - y; direct: e = y - r."))
    integral: Optional[str] = Field(None, description="Integral rule (default the network's).")
    derivative: Optional[str] = Field(None, description="Derivative rule (default the network's).")
    tf: NonNegative = Field(0.0, description="Derivative filter time constant (s); 0: none.")
    limit: Optional[Positive] = Field(None, description="Output limit |c| <= limit (null: none).")
    anti_windup: Literal[ANTI_WINDUP] = Field(  # type: ignore[valid-type]
        _DEFAULTS["anti_windup"], description="At the limit.")
    every: PositiveInt = Field(_DEFAULTS["every"], description=(
        "The controller runs every `every` samples (its step every*h) and holds its output "
        "between them; 1: every sample."))
    rate_limit: Optional[Positive] = Field(None, description=(
        "Largest rate of change of the command, per second, after the limit (null: none)."))
    lag: NonNegative = Field(_DEFAULTS["lag"], description=(
        "Time constant (s) of a first-order actuator lag after the rate limit; 0: none."))

    def controller(self):
        import math

        kw = self.model_dump()
        for key in ("limit", "rate_limit"):
            kw[key] = math.inf if kw[key] is None else kw[key]
        return Controller(**kw)
