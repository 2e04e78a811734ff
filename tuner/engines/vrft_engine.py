"""VRFT engine: the gains from one logged experiment and a reference model, no plant model.

The engine runs :func:`tuner.vrft.vrft` on its log with the controller the
objective simulates: the integral and derivative rules and the controller step
``h`` of the objective's first scenario (the log must be sampled at ``h``), and
the gains the objective leaves free (gains it fixes must be fixed at 0: that is
how P, PI and PD are expressed). The answer is then checked on the loop the
objective knows (its scenarios' plants, the paper's robot by default), as every
engine's answer is:

* ``cost`` and ``metrics``: the objective re-simulated at the VRFT gains;
* ``extra["vrft_cost"]``: ``J_VR`` of the regression (:class:`~tuner.vrft.VRFTResult`);
* ``extra["scenarios"][name]``: per scenario, the closed-loop model-matching
  error ``||x - x_M|| / ||x_M - x0||`` by simulation (``x_M`` the reference
  model's response to the scenario's reference with the loop's timing,
  :mod:`tuner.target`), and, for linear scenarios, the exact stability and gain
  margin of :mod:`tuner.stability`.

VRFT does not look at the objective's weights: it matches the reference model.
Gains outside the objective's bounds are reported clipped to them (the result's
``message`` says so; ``extra["vrft_gains"]`` holds the unclipped ones).
"""

import math

from typing import Any, Literal, Optional

import numpy as np
from pydantic import Field

from tuner._schema import PositiveInt
from tuner.engines._base import Engine, EngineSettings, Tracker, finish, gains_only
from tuner.errors import InputError
from tuner.defaults import GAINS
from tuner.vrft import PREFILTERS

__all__ = ["VRFTEngine", "VRFTSettings"]

_STRUCTURE = {("kp",): "P", ("kp", "ki"): "PI", ("kp", "kd"): "PD", ("kp", "ki", "kd"): "PID"}


class VRFTSettings(EngineSettings):
    """Virtual reference feedback tuning from a logged experiment (docs/data.md)."""

    log: Any = Field(description=(
        "The experiment: CSV with columns t,u,y (and r), sampled at the controller step h; "
        "from Python also an ExperimentLog."))
    reference_model: Any = Field(description=(
        "The wanted closed loop: a plant mapping, e.g. {tf: {num: [...], den: [...]}} "
        "(continuous, sampled by ZOH at the log's step, or discrete with dt = h); from Python "
        "also a Plant or a python-control system."))
    prefilter: Literal[PREFILTERS] = Field("model", description="VRFT prefilter L.")
    instrument: Any = Field(None, description=(
        "A second experiment (same input, independent noise) for instrumental variables."))
    ar_order: PositiveInt = Field(10, description="AR order of the 'spectrum' prefilter.")


class VRFTEngine(Engine):
    """Virtual reference feedback tuning from a log, verified on the objective's loop.

    Settings: :class:`VRFTSettings` (``seed`` and ``start`` are accepted for the
    common interface: VRFT is deterministic and needs no start).
    """

    name = "vrft"
    Settings = VRFTSettings
    config_types = {"log": str, "reference_model": dict, "instrument": Optional[str]}

    def _prepare(self):
        from tuner.logs import as_log
        from tuner.target import Target

        self.log = _read(as_log, self.log, "log")
        self.instrument = None if self.instrument is None else _read(as_log, self.instrument,
                                                                     "instrument")
        try:
            self.target = Target.from_model(self.reference_model)
        except InputError as exc:
            raise ValueError(str(exc).replace("target.model", "reference_model", 1)) from None
        self.reference_model = self.target.model

    def settings(self):
        """The engine's settings as a dict (the logs by name, the model as its mapping)."""
        return {**super().settings(), "log": self.log.name,
                "reference_model": self.reference_model.to_config(),
                "instrument": None if self.instrument is None else self.instrument.name}

    @gains_only
    def tune(self, objective, progress=None):
        """VRFT gains for ``objective``'s controller; a :class:`~tuner.result.TuneResult`.

        Raises
        ------
        ValueError
            The objective fixes a gain at a non-zero value, or the log's step is not
            the first scenario's controller step ``h``.
        """
        from tuner.logs import STEP_RTOL
        from tuner.vrft import vrft

        bad = {g: v for g, v in objective.fixed.items() if v != 0}
        if bad:
            g, v = next(iter(bad.items()))
            raise ValueError(f"vrft engine: fixed.{g} = {v:g}; VRFT tunes the free gains with "
                             "the others fixed at 0")
        s = objective.scenarios[0].settings
        if not math.isclose(self.log.dt, s.h, rel_tol=STEP_RTOL):
            raise ValueError(f"vrft engine: {self.log.name} is sampled at {self.log.dt:g} s; the "
                             f"objective's controller runs at h = {s.h:g} s (log at h)")
        tracker = Tracker(objective, progress)
        res = vrft(self.log, self.reference_model, structure=_STRUCTURE[objective.free],
                   integral=s.integral, derivative=s.derivative, h=s.h, prefilter=self.prefilter,
                   instrument=self.instrument, ar_order=self.ar_order)
        z = objective.free_vector(res.gains)
        clipped = objective.clip(z)
        tracker.evaluate(clipped)
        message = ""
        if not np.array_equal(clipped, z):
            out = [f"{g}={res.gains[g]:.6g}" for g, a, b in zip(objective.free, z, clipped)
                   if a != b]
            message = (f"VRFT gains outside the objective's bounds ({', '.join(out)}); reported "
                       "clipped to the bounds")
        gains = objective.gains_dict(clipped)
        extra = {"vrft_cost": res.cost, "vrft_gains": res.gains, "structure": res.structure,
                 "samples": res.samples, "instrumental": res.instrumental,
                 "scenarios": {sc.name: self._verify(gains, sc.settings)
                               for sc in objective.scenarios}}
        return finish(tracker, self.name, self.settings(), self.seed, z=clipped, message=message,
                      extra=extra)

    def _verify(self, gains, settings):
        """Model matching by simulation, exact stability and gain margin on one scenario."""
        from tuner.simulator import simulate
        from tuner.stability import gain_margin, is_linear, is_stable

        kp, ki, kd = (gains[g] for g in GAINS)
        x = simulate(kp, ki, kd, settings=settings).x
        x_m = self.target.response(settings)
        with np.errstate(over="ignore", invalid="ignore"):
            err = float(np.linalg.norm(x - x_m) / np.linalg.norm(x_m - x_m[0]))
        out = {"matching_error": err if math.isfinite(err) else None,
               "stable": None, "gain_margin": None}
        if is_linear(settings):
            margin = float(gain_margin(kp, ki, kd, settings=settings))
            out.update(stable=bool(is_stable(kp, ki, kd, settings=settings)),
                       gain_margin=margin if math.isfinite(margin) else None)
        return out


def _read(as_log, value, what):
    """A log argument as an ExperimentLog; bad files are ``ValueError`` naming ``what``."""
    try:
        return as_log(value, what)
    except InputError as exc:
        raise ValueError(f"{what}: {exc}") from None
