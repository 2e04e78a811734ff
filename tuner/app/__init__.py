"""``tuner app``: a tuning app in the browser, on a Bokeh server (``docs/app.md``).

A plant in (a benchmark of ``configs/plants.yaml``, a pasted tf/zpk/ss mapping, an
identified ``model.yaml``, or a log identified on the page), one slider from
"faster" to "more robust" that drives :func:`tuner.tune` with an ``Ms`` target, raw
sliders per gain, and every plot redrawn on each move: the set-point and load
responses beside the previous design, the control signal with its limits, the
Nyquist curve with the margins and the ``Ms`` circle, the Bode plot, the stability
map of two gains. Any engine runs in the session's worker process with progress
and cancel; exports (C, Python, ROS 2) and "save as config" download from the page.

The modules, from the plain computations up:

- :mod:`tuner.app.forms`: the page's fields read into a :class:`~tuner.app.forms.Problem`
  (one-line errors; YAML read safely, never evaluated);
- :mod:`tuner.app.compute`: a problem prepared (:func:`~tuner.app.compute.prepare`),
  one gain triple drawn (:func:`~tuner.app.compute.evaluate`), the stability map;
- :mod:`tuner.app.saving`: the exports and the study config ``tuner run`` reproduces;
- :mod:`tuner.app.sources`: what ``tuner app CONFIG | --plant PLANT.yaml`` starts with;
- :mod:`tuner.app.worker`: the session's worker process (engines, identification);
- :mod:`tuner.app.page`: the Bokeh document of one session;
- :mod:`tuner.app.server`: the local server (:func:`~tuner.app.server.serve`).
"""

__all__ = ["serve"]


def serve(*args, **kwargs):
    """Start the app's server and block (:func:`tuner.app.server.serve`)."""
    from tuner.app.server import serve as _serve

    return _serve(*args, **kwargs)
