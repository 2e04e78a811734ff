"""The strict schema parts every pydantic model of tuner shares, and one-line errors.

Config sections (:mod:`tuner.config`) and engine settings (each engine's
``Settings``, :mod:`tuner.engines`) are strict pydantic models built from these
parts: unknown keys are errors, types are not coerced (``True`` is not a number,
``"5"`` is not an integer), numbers must be finite. :func:`format_error` turns a
pydantic error into one line naming the key path, e.g.
``engines[1].budget: must be > 0 (got -5)``.
"""

import re
from typing import Annotated

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from tuner._checks import plain

__all__ = ["Finite", "NonNegative", "Positive", "PositiveInt", "Range", "Seed", "Strict",
           "format_error", "parse", "sequence", "validate_file"]

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
PositiveInt = Annotated[int, Field(gt=0)]
Seed = Annotated[int, Field(ge=0)]
Range = Annotated[list[Finite], Field(min_length=2, max_length=2)]


def _tuple_to_list(value):
    return list(value) if isinstance(value, tuple) else value


def sequence(item):
    """A list of ``item`` that also takes a tuple (from Python; YAML gives lists)."""
    return Annotated[list[item], BeforeValidator(_tuple_to_list)]


class Strict(BaseModel):
    """Base of every schema: unknown keys forbidden, strict types, immutable."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


_MESSAGES = {
    "greater_than": "must be > {gt}",
    "greater_than_equal": "must be >= {ge}",
    "less_than": "must be < {lt}",
    "less_than_equal": "must be <= {le}",
    "finite_number": "must be finite",
    "extra_forbidden": "unknown key",
    "missing": "required key is missing",
    "float_type": "must be a number",
    "int_type": "must be an integer",
    "string_type": "must be a string",
    "bool_type": "must be true or false",
    "list_type": "must be a list",
    "dict_type": "must be a mapping",
    "model_type": "must be a mapping",
    "too_short": "needs at least {min_length} item(s)",
    "too_long": "takes at most {max_length} item(s)",
}


def _loc(parts):
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _model_at(model, loc):
    """The pydantic model class the location ``loc`` (without its last part) lies in,
    or ``None`` where the path goes through a type this cannot follow."""
    import typing

    current = model
    for part in loc[:-1]:
        if isinstance(part, int) or part == "[key]":
            continue
        if isinstance(current, list):  # a union of models: the tag in the path picks one
            current = next((m for m in current if _tagged(m, part)), None)
            continue
        if not (isinstance(current, type) and issubclass(current, BaseModel)):
            return None
        f = current.model_fields.get(part)
        if f is None:  # a union's tag (an engine name) in the path
            continue
        kind = f.annotation
        # unwrap Optional[X], list[X], Annotated[X, ...] down to a model
        for _ in range(6):
            args = [a for a in typing.get_args(kind) if a is not type(None)]
            if isinstance(kind, type) and issubclass(kind, BaseModel):
                break
            if typing.get_origin(kind) is typing.Annotated:
                kind = typing.get_args(kind)[0]
                continue
            models = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
            if len(models) == 1:
                kind = models[0]
                break
            if len(models) > 1:  # a discriminated union (the engines): the next part is its tag
                kind = models
                break
            kind = args[0] if len(args) == 1 or typing.get_origin(kind) is list else None
            if kind is None:
                return None
        current = kind
    return current if isinstance(current, type) and issubclass(current, BaseModel) else None


def _tagged(model, tag):
    """Whether a model of a discriminated union carries ``tag`` (a ``Literal`` field)."""
    import typing

    return any(typing.get_origin(f.annotation) is typing.Literal
               and tag in typing.get_args(f.annotation) for f in model.model_fields.values())


def _unknown_key(model, loc):
    """`` (did you mean 'x'?); expected one of a, b, c`` for an unknown key at ``loc``."""
    from tuner._checks import did_you_mean

    owner = _model_at(model, loc) if model is not None else None
    if owner is None:
        return ""
    keys = list(owner.model_fields)
    return f"{did_you_mean(loc[-1], keys)}; expected one of {', '.join(keys)}"


def format_error(err, drop=(), model=None):
    """One line for a pydantic error dict: ``key.path: problem (got value)``.

    ``drop`` names path elements to leave out (a discriminated union puts the
    tag, e.g. the engine name, into the path). With ``model`` (the validated model
    class), an unknown key lists the keys allowed where it stands, with a "did you
    mean" for a near miss.
    """
    kind = err["type"]
    loc = [p for p in err["loc"] if p != "[key]" and p not in drop]
    ctx = err.get("ctx", {})
    if kind == "extra_forbidden":
        msg = "unknown key" + _unknown_key(model, list(err["loc"]))
    elif kind in _MESSAGES:
        msg = _MESSAGES[kind].format(**ctx)
    elif kind == "literal_error":
        msg = f"must be one of {ctx.get('expected', '')}"
    elif kind == "union_tag_invalid":
        msg = f"unknown engine {ctx.get('tag')!r}; expected one of {ctx.get('expected_tags')}"
    elif kind == "union_tag_not_found":
        msg = "needs a 'name' naming the engine"
    elif kind == "value_error":
        msg = str(ctx.get("error", err["msg"]))
        # our validators name the sub-key first: "kp: empty range" -> path.kp: empty range
        head = re.match(r"(\w+(?:\[\d+\]|\.\w+)*): (.*)", msg)
        if head:
            loc.append(head.group(1))
            msg = head.group(2)
    else:
        msg = err["msg"]
    got = ""
    if kind not in ("missing", "union_tag_not_found") and "input" in err and not isinstance(
            err["input"], (dict, BaseModel)):
        got = f" (got {plain(err['input'])!r})"
    # a whole-config check names its keys itself (a network's "controller 'outer': ...")
    return f"{_loc(loc)}: {msg}{got}" if _loc(loc) else f"{msg}{got}"


def parse(model, values):
    """``model(**values)``, with a pydantic error turned into one-line ``TypeError``
    (a wrong type or an unknown key) or ``ValueError`` (a bad value)."""
    try:
        return model(**values)
    except ValidationError as exc:
        err = exc.errors()[0]
        message = format_error(err, model=model)
        kind = err["type"]
        if kind == "extra_forbidden" or kind.endswith("_type") or kind == "missing":
            raise TypeError(message) from None
        raise ValueError(message) from None


def validate_file(model, path, drop=()):
    """Read the YAML file ``path`` and validate it against the pydantic ``model``.

    Every problem is one :class:`~tuner.errors.ConfigError` line naming the file
    and the key (``drop`` as for :func:`format_error`).
    """
    from pathlib import Path

    from tuner.errors import ConfigError
    from tuner.yaml_io import load_yaml

    path = Path(path)
    data = load_yaml(path)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path}: {format_error(_first(exc.errors()), drop, model)}") from None


def _first(errors):
    """The error to report: a misspelt key is both unknown and the missing key it stands
    for, so an unknown key close to a missing one beside it comes first."""
    import difflib

    missing = {(tuple(e["loc"][:-1]), str(e["loc"][-1])) for e in errors
               if e["type"] == "missing" and e["loc"]}
    for e in errors:
        if e["type"] == "extra_forbidden" and e["loc"]:
            parent, name = tuple(e["loc"][:-1]), str(e["loc"][-1])
            near = [m for p, m in missing if p == parent]
            if difflib.get_close_matches(name, near, n=1, cutoff=0.75):
                return e
    return errors[0]
