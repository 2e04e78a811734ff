"""The one YAML reader: a mapping from a file, duplicate keys refused, every failure one line.

Configs, plant files, reference models and hardware studies are read here
(:func:`load_yaml`), so that each is read the same way: at most
:data:`tuner.limits.MAX_YAML_BYTES`, YAML's safe subset only (no object is ever built
from a tag), ``1e-6`` read as a number, a duplicate key an error.
"""

import os
import re
from pathlib import Path
from typing import Any

import yaml

from tuner.errors import ConfigError

__all__ = ["load_yaml", "parse_yaml"]


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys instead of keeping the last one."""


def _mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue  # '<<: *anchor' merge keys: construct_mapping merges them (own keys win)
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            mark = key_node.start_mark
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)
# YAML 1.1 (PyYAML) reads 1e-6 and 1E+3 as strings: accept exponents without a dot as floats
_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def load_yaml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a YAML mapping; every failure is a one-line :class:`~tuner.errors.ConfigError`.

    Examples
    --------
    >>> import tempfile, os
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = os.path.join(d, "plant.yaml")
    ...     _ = open(path, "w").write("tf: {num: [1.0], den: [1.0, 1e-3]}")
    ...     load_yaml(path)
    {'tf': {'num': [1.0], 'den': [1.0, 0.001]}}
    """
    from tuner.io import read_input
    from tuner.limits import MAX_YAML_BYTES

    path = Path(path)
    return parse_yaml(read_input(path, "a YAML file", ConfigError, limit=MAX_YAML_BYTES), path)


def parse_yaml(text: str, name: str | os.PathLike[str]) -> dict[str, Any]:
    """:func:`load_yaml` of a text (safe YAML, duplicate keys refused); ``name`` names it
    in errors.

    Examples
    --------
    >>> parse_yaml("tf: {num: [1], den: [1, 1]}", "pasted")
    {'tf': {'num': [1], 'den': [1, 1]}}
    >>> parse_yaml("a: 1\\na: 2", "pasted")
    Traceback (most recent call last):
    ...
    tuner.errors.ConfigError: pasted:2:1: YAML syntax error: duplicate key 'a'
    """
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{name}{where}: YAML syntax error: {problem}") from None
    if data is None:
        raise ConfigError(f"{name}: empty config file")
    if not isinstance(data, dict):
        raise ConfigError(f"{name}: the top level must be a mapping of keys (got {type(data).__name__})")
    return data
