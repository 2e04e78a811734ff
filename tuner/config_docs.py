"""The config reference ``docs/config.md``, generated from the schemas.

Regenerate it after changing a schema or an engine's settings::

    python -m tuner.config_docs > docs/config.md
"""

from typing import Literal, Union

from pydantic import BaseModel

from tuner.config import HardwareConfig, MapConfig, StudyConfig

__all__ = ["config_reference"]


def config_reference() -> str:
    """Markdown reference of every config key, generated from the schema."""
    from tuner.relay_experiment import RelayExperiment

    lines = ["# Configuration reference", "",
             "Generated from the schemas by `python -m tuner.config_docs` — do not edit by hand.",
             "Unknown keys are errors; numbers must be finite; types are not coerced.", ""]
    seen = set()

    def walk(model, prefix):
        if model.__name__ in seen and prefix:
            return
        lines.append(f"## `{prefix or '<top level>'}` ({model.__name__})")
        lines.append("")
        if model.__doc__:
            lines.append(model.__doc__.strip().splitlines()[0])
            lines.append("")
        lines.append("| key | type | default | description |")
        lines.append("|---|---|---|---|")
        nested = []
        for name, f in model.model_fields.items():
            kind = _type_name(f.annotation)
            default = "required" if f.is_required() else (
                "{}" if f.default_factory is not None else repr(f.default))
            if f.default_factory is not None:
                try:
                    value = f.default_factory()
                    if isinstance(value, list):
                        value = [v.model_dump(exclude_none=True) if isinstance(v, BaseModel) else v
                                 for v in value]
                    elif isinstance(value, BaseModel):
                        value = value.model_dump(exclude_none=True)
                    default = repr(value)
                except TypeError:
                    default = "{}"
            desc = (f.description or "").replace("|", "\\|")
            lines.append(f"| `{name}` | {kind} | `{default}` | {desc} |")
            for sub in _models_in(f.annotation):
                nested.append((sub, f"{prefix + '.' if prefix else ''}{name}"))
        lines.append("")
        seen.add(model.__name__)
        for sub, where in nested:
            walk(sub, where)

    walk(StudyConfig, "")
    lines += ["# Map configs (`tuner map`)", ""]
    walk(MapConfig, "")
    lines += ["# Hardware configs (`tuner ask`, `tuner tell`)", ""]
    walk(HardwareConfig, "")
    lines += ["# Relay experiments (`--relay RELAY.yaml`; docs/relay.md)", ""]
    walk(RelayExperiment, "")
    return "\n".join(lines) + "\n"


def _type_name(annotation):
    return f"`{_spell(annotation)}`".replace("|", "\\|")


def _spell(a):
    """Readable spelling of a type annotation."""
    import typing

    origin = typing.get_origin(a)
    args = typing.get_args(a)
    if origin is typing.Annotated:
        return _spell(args[0])
    if origin is Literal:
        return " | ".join(repr(v) for v in args)
    if origin is Union:
        parts = [_spell(x) for x in args if x is not type(None)]
        text = " | ".join(parts)
        return f"{text} | null" if type(None) in args else text
    if origin in (list, dict):
        return f"{origin.__name__}[{', '.join(_spell(x) for x in args)}]"
    return getattr(a, "__name__", repr(a))


def _models_in(annotation):
    found = []

    def visit(a):
        if isinstance(a, type) and issubclass(a, BaseModel):
            found.append(a)
            return
        for arg in getattr(a, "__args__", ()) or ():
            visit(arg)
        meta = getattr(a, "__metadata__", None)
        if meta:
            visit(a.__origin__)

    visit(annotation)
    return found


if __name__ == "__main__":  # python -m tuner.config_docs > docs/config.md
    import sys

    sys.stdout.write(config_reference())
