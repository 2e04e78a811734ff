"""What ``tuner app [CONFIG | --plant PLANT.yaml] [--h H]`` starts the page with.

- a plants study config (``configs/plants.yaml``, the default in a checkout): its
  benchmark plants in the page's list, the first one shown, its rules and constraints;
- a config saved by the page (``study: tuning`` with ``simulation.plant``, one
  weighted scenario, a set-point or load step): that plant, loop and constraints, its
  reference gains as the design drawn;
- a plant file (a tf/zpk/ss mapping or an identified ``model.yaml``), with the
  controller step ``h`` (a discrete plant's own ``dt`` by default).

Every problem is one line (:class:`~tuner.errors.InputError`), before the server starts.
"""

from dataclasses import dataclass
from pathlib import Path

import yaml

from tuner.app.forms import INTEGRALS, Problem, plant_mapping
from tuner.defaults import GAINS
from tuner.design import DEFAULT_MS, STRUCTURES
from tuner.errors import InputError

__all__ = ["Entry", "Start", "default_config", "load_start", "plant_text"]


@dataclass(frozen=True)
class Entry:
    """One plant of the page's list.

    Attributes
    ----------
    name, title : str
    plant : dict
    h : float
    horizon : float or None
    """

    name: str
    title: str
    plant: dict
    h: float
    horizon: float | None = None


@dataclass(frozen=True)
class Start:
    """The page as it opens.

    Attributes
    ----------
    entries : tuple of Entry
        The plant list (empty for a single plant).
    problem : Problem or None
        The first problem; ``None`` until the page is given what it lacks (``note``).
    text : str
        The plant mapping shown in the page's text box.
    gains : dict or None
        The gains drawn first (a saved config's reference); ``None``: tune on opening.
    engine : str
        The engine of the first design.
    note : str
        What was loaded, or what the page still needs.
    name : str
        How the page names the plant of ``text``.
    """

    entries: tuple = ()
    problem: Problem | None = None
    text: str = ""
    gains: dict | None = None
    engine: str = "auto"
    note: str = ""
    name: str = "pasted"


def plant_text(mapping):
    """The YAML text of a plant mapping as the page's text box shows it.

    Examples
    --------
    >>> print(plant_text({"tf": {"num": [1.0], "den": [1.0, 1.0]}, "delay": 0.5}), end="")
    tf:
      num: [1.0]
      den: [1.0, 1.0]
    delay: 0.5
    """
    return yaml.safe_dump(mapping, default_flow_style=None, sort_keys=False)


def default_config():
    """``configs/plants.yaml`` of the checkout tuner runs from, or of the working folder,
    or ``None``."""
    here = Path(__file__).resolve().parents[2] / "configs" / "plants.yaml"
    for path in (here, Path.cwd() / "configs" / "plants.yaml"):
        if path.is_file():
            return path
    return None


def load_start(config=None, plant=None, h=None):
    """The :class:`Start` of ``tuner app`` (module docstring).

    Parameters
    ----------
    config : str or Path, optional
    plant : str or Path, optional
        A plant mapping file (not with ``config``).
    h : float, optional
        The controller step for ``plant``.
    """
    if config is not None and plant is not None:
        raise InputError("tuner app: give a CONFIG or --plant, not both")
    if h is not None and plant is None:
        raise InputError("--h: goes with --plant (a config gives its own h)")
    if plant is not None:
        return _from_plant(Path(plant), h)
    if config is None:
        config = default_config()
        if config is None:
            return Start(note="paste a plant mapping (tf, zpk or ss) or load a model.yaml")
    from tuner.yaml_io import load_yaml

    path = Path(config)
    kind = load_yaml(path).get("study", "tuning")
    if kind == "plants":
        return _from_plants(path)
    if kind == "tuning":
        return _from_tuning(path)
    raise InputError(f"{path}: study: {kind!r} is not a config the app opens; give a plants "
                     "study config (configs/plants.yaml) or a config saved by the app")


def _from_plant(path, h):
    from tuner.io import read_input
    from tuner.limits import MAX_YAML_BYTES
    from tuner.plant import Plant

    text = read_input(path, "a plant file", limit=MAX_YAML_BYTES)
    mapping = plant_mapping(text, name=f"--plant {path}")
    if h is None:
        p = Plant.from_config(mapping)
        if p.continuous:
            return Start(text=text, note=f"{path.name}: a continuous plant; type the controller "
                                         "step h (s) and press Use this plant",
                     name=path.stem)
        h = float(p.dt)
    return Start(problem=Problem(mapping, path.stem, h=float(h)), text=text,
                 note=f"plant from {path}")


def _from_plants(path):
    from tuner.config import validate_config
    from tuner.studies.plants import PlantsConfig

    cfg = validate_config(PlantsConfig, path)
    entries = tuple(Entry(p.name, p.title or p.name, p.plant, p.h, p.horizon) for p in cfg.plants)
    sim = cfg.simulation
    integral = sim.integral or "trapezoid"
    if integral not in INTEGRALS:
        raise InputError(f"{path}: simulation.integral: the app needs a time-invariant rule "
                         f"({', '.join(INTEGRALS)}; got {integral!r})")
    limits = cfg.objective.constraints.bounds()
    first = entries[0]
    structure = "PID" if "PID" in cfg.structures else cfg.structures[0]
    problem = Problem(first.plant, first.name, structure=structure, h=first.h,
                      integral=integral, derivative=sim.derivative or "backward2",
                      criterion="load", horizon=first.horizon,
                      ms=limits.get("ms", {}).get("max", DEFAULT_MS),
                      pm=limits.get("phase_margin", {}).get("min"),
                      gm=limits.get("gain_margin", {}).get("min"))
    return Start(entries=entries, problem=problem, text=plant_text(first.plant),
                 note=f"{len(entries)} plants from {path}")


def _from_tuning(path):
    from tuner.config import load_config

    cfg, settings = load_config(path)
    weighted = [sc for sc in cfg.scenarios if sc.weight > 0]
    if len(weighted) != 1:
        raise InputError(f"{path}: scenarios: the app shows configs with one weighted scenario "
                         f"(a set-point or a load step; got {len(weighted)})")
    s = settings[weighted[0].name]
    if s.plant is None or s.plant.is_robot:
        raise InputError(f"{path}: simulation.plant: the app needs a plant mapping (tf, zpk "
                         "or ss)")
    criterion = {(1.0, 0.0): "setpoint", (0.0, 1.0): "load"}.get((s.ref, s.disturbance))
    if criterion is None or s.reference_shape != "step" or s.disturbance_start != 0.0:
        raise InputError(f"{path}: scenarios[{cfg.scenarios.index(weighted[0])}]: the app tunes "
                         "for a unit set-point step (ref 1) or a unit load step (ref 0, "
                         "disturbance 1)")
    if s.dt_kin != s.h:
        raise InputError(f"{path}: simulation.dt_kin: the app runs the plant at the controller "
                         f"step (dt_kin = h; got {s.dt_kin:g} and {s.h:g})")
    if set(cfg.objective.weights) != {"iae"}:
        raise InputError(f"{path}: objective.weights: the app tunes the IAE (weights: "
                         "{iae: 1.0})")
    fixed = cfg.fixed.as_dict()
    structure_set = sorted(set(cfg.tune) | (set(fixed) - set(GAINS)))
    if structure_set or s.two_degrees or s.derivative_filter > 0:
        what = ", ".join(structure_set) or "set-point weights, feedforward or a filter"
        raise InputError(f"{path}: the page tunes the one-degree-of-freedom PID without a "
                         f"filter; this config has {what} (tune it with tuner run)")
    held = tuple(g for g in GAINS if g in fixed)
    structure = next((k for k, v in STRUCTURES.items() if v == held), None)
    if structure is None or any(fixed[g] != 0.0 for g in held):
        raise InputError(f"{path}: fixed: the app holds gains at 0 as P, PI, PD or PID do "
                         f"(got {fixed})")
    limits = cfg.objective.constraints.bounds()
    free = [g for g in GAINS if g not in held]
    name = (cfg.name or path.stem).removeprefix("app-")
    problem = Problem(s.plant.to_config(), name, structure=structure, h=s.h,
                      integral=s.integral, derivative=s.derivative, criterion=criterion,
                      horizon=s.horizon, ms=limits.get("ms", {}).get("max"),
                      pm=limits.get("phase_margin", {}).get("min"),
                      gm=limits.get("gain_margin", {}).get("min"), w_max=s.w_max,
                      bounds={g: tuple(getattr(cfg.bounds, g)) for g in free})
    gains = cfg.reference.model_dump()
    return Start(problem=problem, text=plant_text(problem.plant), gains=gains,
                 engine=cfg.engines[0].name, note=f"config {path}: the reference gains drawn")
