"""The study config described from its pydantic model: a commented TOML of the
defaults, and the Markdown reference ``docs/config.md``.

Both walk :class:`altraj.orchestrator.config.StudyConfig`, so a field added to the
model appears in them without further work. A field's unit is read from its name's
suffix (``altitude_m`` -> m, see :data:`UNIT_SUFFIXES`) and its help from the field's
``description`` or, failing that, the section's docstring.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from altraj.orchestrator.config import StudyConfig

#: name suffix -> unit (longest suffix first)
UNIT_SUFFIXES = (
    ("_m2", "m^2"),
    ("_kg", "kg"),
    ("_deg", "deg"),
    ("_s", "s"),
    ("_m", "m"),
)


def unit_of(name: str) -> str:
    """The unit a field's name declares ("" when it has no unit suffix)."""
    return next((unit for suffix, unit in UNIT_SUFFIXES if name.endswith(suffix)), "")


def toml_value(value: Any) -> str:
    """A TOML literal for a JSON-able value (strings, numbers, booleans, arrays)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return ("-inf" if value < 0 else "inf") if math.isinf(value) else "nan"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML literal for {value!r}")


def _sections(
    model: type[BaseModel], data: dict[str, Any], prefix: str = ""
) -> Iterator[tuple[str, type[BaseModel], dict[str, Any]]]:
    """(dotted name, model class, its default values) of every nested section."""
    for name, info in model.model_fields.items():
        sub = _model_class(info)
        if sub is not None:
            dotted = f"{prefix}{name}"
            yield dotted, sub, data[name]
            yield from _sections(sub, data[name], dotted + ".")


def _model_class(info: FieldInfo) -> type[BaseModel] | None:
    annotation = info.annotation
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return None


def _leaves(model: type[BaseModel]) -> Iterator[tuple[str, FieldInfo]]:
    for name, info in model.model_fields.items():
        if _model_class(info) is None:
            yield name, info


def _notes(name: str, info: FieldInfo, value: Any) -> list[str]:
    """Unit ("[-]" for a number without one), allowed values, description."""
    unit = unit_of(name)
    items = [v for v in (value if isinstance(value, list) else [value]) if v is not None]
    numeric = bool(items) and all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in items
    )
    notes = [f"[{unit or '-'}]"] if unit or numeric else []
    choices = get_args(info.annotation) if get_origin(info.annotation) is Literal else ()
    if choices:
        notes.append("one of " + ", ".join(map(str, choices)))
    if info.description:
        notes.append(info.description)
    return notes


def _doc(model: type[BaseModel]) -> str:
    return " ".join((model.__doc__ or "").split())


def _type_name(info: FieldInfo) -> str:
    return str(info.annotation).replace("typing.", "").replace("<class '", "").replace("'>", "")


def defaults_toml() -> str:
    """Every field of the study config with its default, unit and help, as TOML
    that loads back to the defaults (a field whose default is "none" is commented out)."""
    defaults = StudyConfig().model_dump(mode="json")
    lines = [
        "# altraj study config: every field with its default (the example ascent).",
        "# Edit what you need and delete the rest; docs/config.md describes each field.",
    ]
    for dotted, model, values in _sections(StudyConfig, defaults):
        lines += ["", f"[{dotted}]", *(f"# {line}" for line in _wrap(_doc(model), 86))]
        for name, info in _leaves(model):
            value = values[name]
            notes = "; ".join(_notes(name, info, value))
            if value is None:  # TOML has no null: left out, the field keeps its default
                lines.append(f"# {name} = ...  # unset by default; {notes}")
            else:
                lines.append(f"{name} = {toml_value(value)}{'  # ' + notes if notes else ''}")
    return "\n".join(lines) + "\n"


def _wrap(text: str, width: int) -> list[str]:
    out: list[str] = []
    for word in text.split():
        if out and len(out[-1]) + 1 + len(word) <= width:
            out[-1] += " " + word
        else:
            out.append(word)
    return out


def config_markdown() -> str:
    """The reference page docs/config.md (regenerate: ``altraj config --markdown``)."""
    defaults = StudyConfig().model_dump(mode="json")
    lines = [
        "# Study configuration reference",
        "",
        "<!-- generated by `altraj config --markdown > docs/config.md` from the pydantic",
        "     model in orchestrator/config.py; tests/test_config_command.py fails when stale -->",
        "",
        "One TOML file, passed with `--config FILE`. Every field has a default (the example",
        "ascent of MODEL.md), so an empty file, or none, is the default study. Get every",
        "field as a commented file with `altraj config --defaults > study.toml`, the JSON",
        "schema with `altraj config --schema`. A wrong value is reported in one line",
        "naming the field.",
    ]
    for dotted, model, values in _sections(StudyConfig, defaults):
        lines += ["", f"## `[{dotted}]`", "", _doc(model), ""]
        lines += ["| field | type | unit | default | meaning |", "|---|---|---|---|---|"]
        for name, info in _leaves(model):
            value = values[name]
            default = "unset" if value is None else f"`{toml_value(value)}`"
            unit = unit_of(name) or "-"
            notes = [n for n in _notes(name, info, value) if not n.startswith("[")]
            meaning = "; ".join(notes).replace("|", "\\|")
            type_name = _type_name(info).replace("|", "\\|")
            lines.append(f"| `{name}` | {type_name} | {unit} | {default} | {meaning} |")
    return "\n".join(lines) + "\n"


def config_schema() -> str:
    """The JSON schema of the study config (pydantic's), indented."""
    return json.dumps(StudyConfig.model_json_schema(), indent=2) + "\n"


def toml_document(data: dict[str, Any]) -> str:
    """A nested mapping of JSON values as TOML: scalars and arrays first, then one
    ``[table]`` per nested mapping (None values are left out: TOML has no null)."""
    lines: list[str] = []

    def table(values: dict[str, Any], name: str) -> None:
        leaves = [(k, v) for k, v in values.items() if not isinstance(v, dict) and v is not None]
        if name and leaves:
            lines.extend(["", f"[{name}]"] if lines else [f"[{name}]"])
        lines.extend(f"{k} = {toml_value(v)}" for k, v in leaves)
        for k, v in values.items():
            if isinstance(v, dict):
                table(v, f"{name}.{k}" if name else k)

    table(data, "")
    return "\n".join(lines) + "\n"
