"""Reproducible studies, installed as ``tuner.studies``.

Each study is a module with a strict config schema, ``load(path)`` (validate a
config, return it with its resolved settings) and ``run(path, out_dir, *, resume,
workers, force, progress)`` returning a :class:`tuner.study.StudyOutcome`. A
config names its study in its ``study:`` key; :data:`STUDIES` is the one list of
names. Each module also runs as a script: ``python -m tuner.studies.NAME CONFIG``.
"""

import importlib

__all__ = ["STUDIES", "get_study"]

#: Study name (a config's ``study:`` key) -> its module in this package.
STUDIES = {
    "paper_figures": "tuner.studies.paper_figures",
    "p_vs_pid": "tuner.studies.p_vs_pid",
    "numerics": "tuner.studies.numerics",
    "robot_from_data": "tuner.studies.robot_from_data",
    "plants": "tuner.studies.plants",
    "gain_schedule": "tuner.studies.gain_schedule",
    "cascade": "tuner.studies.cascade",
    "robot_plane": "tuner.studies.robot_plane",
    "network": "tuner.studies.network",
}


def get_study(name):
    """The module of the study ``name``.

    Parameters
    ----------
    name : str
        A key of :data:`STUDIES`.

    Raises
    ------
    KeyError
        For a name not in :data:`STUDIES` (the message lists the known ones).

    Examples
    --------
    >>> get_study("p_vs_pid").__name__
    'tuner.studies.p_vs_pid'
    """
    try:
        module = STUDIES[name]
    except (KeyError, TypeError):
        raise KeyError(f"unknown study {name!r}; known studies: {', '.join(STUDIES)}") from None
    return importlib.import_module(module)
