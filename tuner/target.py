"""Target responses for model-reference tuning: what the closed loop should do.

An objective with a ``target`` weights the ``tracking`` metric
(:func:`tuner.metrics.tracking_error`), ``h*sum_k (x_k - x_target_k)^2`` over the
samples ``k = 0 .. N-1`` of each scenario. The target is one of:

``{model: PLANT}``
    A reference model ``M`` from reference to output, any plant mapping of
    :meth:`tuner.Plant.from_config` (``tf``, ``zpk``, ``ss``, ``delay``), e.g. a
    second-order response with chosen damping and settling time. It is
    discretised by zero-order hold at the controller step ``h`` (a discrete
    model must have ``dt == h``, a delay must be a whole number of steps) and
    driven by the scenario's reference with tuner's loop timing: the reference
    ``ref_k`` is held over ``[t_k, t_{k+1})`` and first moves ``x_{k+1}``, the
    model starts at rest, so ``x_target = x0 + M (ref - x0)``, ``x_target_0 = x0``.
``{csv: PATH}``
    A sampled response: a CSV file with header ``t,x`` (and optionally the
    ``e,w`` columns that ``tuner simulate --csv`` writes, which are not used),
    ``t`` strictly increasing and covering ``[0, horizon]``; it is linearly
    interpolated onto the sample times ``t_k = k*h``.

Examples
--------
A second-order target with damping 0.8 and natural frequency 2 rad/s:

>>> from tuner.target import Target
>>> from tuner.settings import make_settings
>>> m = Target.from_config({"model": {"tf": {"num": [4.0], "den": [1.0, 3.2, 4.0]}}})
>>> x = m.response(make_settings(horizon=5.0))
>>> x.shape, float(x[0]), round(float(x[-1]), 3)
((501,), 0.0, 1.0)
"""

import math
from dataclasses import dataclass, field

import numpy as np

from tuner.errors import InputError

__all__ = ["TARGET_KINDS", "Target"]

#: The keys of a target mapping (exactly one).
TARGET_KINDS = ("model", "csv")
# the target CSV may cover the horizon up to this fraction of a step short (rounding)
_COVER_TOL = 1e-9


@dataclass(frozen=True)
class Target:
    """A target response (see the module docstring). Build with :meth:`from_config`,
    :meth:`from_model` or :meth:`from_samples`.

    Attributes
    ----------
    kind : {"model", "csv"}
    model : tuner.Plant or None
        The reference model (``kind == "model"``).
    t, x : tuple of float or None
        The samples (``kind == "csv"``).
    path : str or None
        The CSV file the samples came from.
    """

    kind: str
    model: object = None
    t: tuple | None = field(default=None, repr=False)
    x: tuple | None = field(default=None, repr=False)
    path: str | None = None

    @classmethod
    def from_model(cls, model):
        """A reference-model target from a :class:`tuner.Plant`, a python-control
        system or a plant mapping."""
        from tuner.plant import PlantError, as_plant

        try:
            plant = as_plant(model, "target.model")
        except PlantError as exc:
            raise InputError(str(exc)) from None
        if plant is None:
            raise InputError("target.model: needs a plant mapping (tf, zpk or ss)")
        return cls(kind="model", model=plant)

    @classmethod
    def from_samples(cls, t, x, path=None):
        """A sampled target from arrays ``t`` (strictly increasing) and ``x``."""
        where = f"target.csv: {path}" if path is not None else "target"
        t = np.asarray(t, dtype=float)
        x = np.asarray(x, dtype=float)
        if t.ndim != 1 or t.shape != x.shape or t.shape[0] < 2:
            raise InputError(f"{where}: needs t and x of the same length >= 2")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
            raise InputError(f"{where}: values must be finite")
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            raise InputError(f"{where}: t must increase strictly (sample {int(bad[0]) + 2}: "
                             f"{float(t[bad[0] + 1])!r} after {float(t[bad[0]])!r})")
        return cls(kind="csv", t=tuple(t.tolist()), x=tuple(x.tolist()),
                   path=None if path is None else str(path))

    @classmethod
    def from_config(cls, mapping):
        """A target from ``{model: PLANT}`` or ``{csv: PATH}`` (errors name ``target.*``)."""
        if isinstance(mapping, Target):
            return mapping
        if not isinstance(mapping, dict):
            raise InputError(f"target: must be a mapping with model or csv (got "
                             f"{type(mapping).__name__})")
        unknown = sorted(set(mapping) - set(TARGET_KINDS), key=str)
        if unknown:
            raise InputError(f"target.{unknown[0]}: unknown key; expected model or csv")
        if len(mapping) != 1:
            raise InputError("target: needs exactly one of model, csv")
        if "model" in mapping:
            return cls.from_model(mapping["model"])
        path = mapping["csv"]
        if not isinstance(path, str) or not path.strip():
            raise InputError(f"target.csv: must be a file path (got {path!r})")
        from tuner.logs import read_columns

        columns, _ = read_columns(path, ("t", "x"), ("e", "w"), what="a target response")
        return cls.from_samples(columns["t"], columns["x"], path=path)

    def to_config(self):
        """The target as a mapping (for results files)."""
        if self.kind == "model":
            return {"model": self.model.to_config()}
        if self.path is not None:
            return {"csv": self.path}
        return {"samples": len(self.t)}

    def response(self, settings):
        """The target at the samples ``k = 0 .. N`` of one scenario.

        Parameters
        ----------
        settings : SimulationSettings

        Returns
        -------
        ndarray, shape (N + 1,)
        """
        from tuner.loop import describe

        loop = describe(settings)
        n = settings.steps
        if self.kind == "csv":
            return self._interpolated(settings)
        return loop.x0 + _model_response(self.model, loop.inputs.ref - loop.x0, settings.h, n)

    def _interpolated(self, settings):
        t = np.arange(settings.steps + 1) * settings.h
        ts = np.asarray(self.t)
        tol = _COVER_TOL * settings.h + 1e-12 * settings.horizon
        if ts[0] > tol or ts[-1] < settings.horizon - tol:
            raise InputError(f"target.csv: {self.path or 'the samples'} cover(s) t in "
                             f"[{ts[0]:g}, {ts[-1]:g}] s; the scenario runs over "
                             f"[0, {settings.horizon:g}] s")
        return np.interp(t, ts, np.asarray(self.x))


def _model_response(plant, u, h, n):
    """Output of ``plant`` sampled at ``h`` for input ``u`` (``n + 1`` samples), at rest
    at first; ``u_k`` is held over ``[t_k, t_{k+1})`` and first moves ``y_{k+1}``."""
    from tuner.plant import PlantError

    if plant.dt is not None and not math.isclose(plant.dt, h, rel_tol=1e-9):
        raise InputError(f"target.model: dt: the discrete model's sample time {plant.dt:g} s "
                         f"must equal the controller step h = {h:g} s")
    try:
        sampled = plant.discretize(h)
    except PlantError as exc:
        raise InputError(f"target.model: {exc}") from None
    a, b, c, d = sampled.a, sampled.b, sampled.c, sampled.delay_steps
    v = np.concatenate([np.zeros(d), u])[:n + 1]
    z = np.zeros(b.shape[0])
    y = np.empty(n + 1)
    for k in range(n + 1):
        y[k] = c @ z
        z = a @ z + b * v[k]
    return y
