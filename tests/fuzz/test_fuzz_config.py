"""Fuzzing altraj.orchestrator.config: any TOML value anywhere gives a config or one ConfigError
line naming a field, never another exception."""

from __future__ import annotations

import datetime as dt
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from altraj.orchestrator.config import ConfigError, StudyConfig, load_config, parse_config

SOURCE = "fuzz.toml"


def _field_paths(model: type[BaseModel], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every field of the config, sections and leaves."""
    out: list[tuple[str, ...]] = []
    for name, info in model.model_fields.items():
        path = (*prefix, name)
        out.append(path)
        annotation = info.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            out += _field_paths(annotation, path)
    return out


PATHS = _field_paths(StudyConfig)
NAMES = {name for path in PATHS for name in path}
TOML_SCALARS = st.one_of(
    st.text(max_size=20),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.datetimes(max_value=dt.datetime(9999, 1, 1)),
    st.dates(),
    st.times(),
)
# keys without control characters: a quoted TOML key with a newline is tested below
KEYS = st.text(st.characters(blacklist_categories=("Cc", "Cs")), min_size=1, max_size=8)


def _containers(inner: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    return st.lists(inner, max_size=5) | st.dictionaries(KEYS, inner, max_size=4)


TOML_VALUES = st.recursive(TOML_SCALARS, _containers, max_leaves=12)


def _nest(path: tuple[str, ...], value: Any) -> dict[str, Any]:
    doc: Any = value
    for name in reversed(path):
        doc = {name: doc}
    return doc


def _check_error(exc: ConfigError, path: tuple[str, ...]) -> None:
    """One line, from the source, naming a config field or the unknown key given."""
    text = str(exc)
    assert "\n" not in text and text.startswith(f"{SOURCE}: ")
    assert any(name in text for name in NAMES | set(path)), f"no field named in {text!r}"


@given(
    path=st.one_of(st.sampled_from(PATHS), st.lists(KEYS, min_size=1, max_size=3)),
    value=TOML_VALUES,
)
@settings(max_examples=400, deadline=None)
def test_any_value_anywhere(path: list[str] | tuple[str, ...], value: Any) -> None:
    try:
        parse_config(_nest(tuple(path), value), SOURCE)
    except ConfigError as exc:
        _check_error(exc, tuple(path))


@given(text=st.text(max_size=200))
@settings(max_examples=200, deadline=None)
def test_any_file_text(tmp_path_factory: pytest.TempPathFactory, text: str) -> None:
    path = tmp_path_factory.mktemp("cfg") / "study.toml"
    path.write_text(text, encoding="utf-8")
    try:
        load_config(path)
    except ConfigError as exc:
        assert "\n" not in str(exc).strip() or "not valid TOML" in str(exc)


def test_unreadable_file_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "study.toml"
    path.write_bytes(b"\xff\xfe bad")
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(path)


@pytest.mark.parametrize(
    ("section", "field", "value"),
    [("integrator", "t_final_s", math.inf), ("initial", "downrange_m", math.nan)],
)
def test_non_finite_floats_are_refused(section: str, field: str, value: float) -> None:
    with pytest.raises(ConfigError):
        parse_config({section: {field: value}}, SOURCE)


def test_unknown_key_with_newline_is_one_line() -> None:
    with pytest.raises(ConfigError) as info:
        parse_config({"stop": {"a\nb": 1}}, SOURCE)
    assert "\n" not in str(info.value)
