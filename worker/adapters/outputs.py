"""Read y = (CD, CL, Cm, mdot_air) from what an external code left behind.

Three formats, each a function ``text -> {name: value}``:

* ``json``: an object ``{"CD": ..., "CL": ..., "Cm": ..., "mdot_air": ...}``;
* ``keyvalue``: one output per line, ``CD = 0.01``, ``CD: 0.01``, ``CD 0.01`` or
  Dakota's results order ``0.01 CD``; blank lines, ``#`` comments and other names
  are ignored;
* ``regex``: a pattern with named groups among ``CD``, ``CL``, ``Cm``, ``mdot_air``,
  searched over the whole text (a log); for each name the last match wins, so a
  pattern may hold all four groups or alternate between them.

A parser raises ``ValueError`` on text it cannot read; :func:`read_y` turns that,
and anything missing, unparsable or non-finite, into an ``invalid_output`` failure.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import Y_NAMES
from altraj.worker.adapters.base import AdapterFailure, FailureClass, checked_output

_SEPARATORS = re.compile(r"[\s=:,]+")


Parser = Callable[[str], dict[str, Any]]


def _invalid(message: str) -> AdapterFailure:
    return AdapterFailure(FailureClass.INVALID_OUTPUT, message)


def parse_json(text: str) -> dict[str, Any]:
    """The JSON object in ``text``; a truncated or non-object document is invalid."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"JSON must be an object with keys {Y_NAMES}, got {type(data).__name__}")
    return data


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def parse_keyvalue(text: str) -> dict[str, Any]:
    """Outputs named on their own line, name before or after the value."""
    found: dict[str, Any] = {}
    for line in text.splitlines():
        tokens = _SEPARATORS.split(line.split("#", 1)[0].strip())
        if len(tokens) != 2:
            continue
        first, second = tokens
        if first in Y_NAMES:
            found[first] = second
        elif second in Y_NAMES and _is_number(first):
            found[second] = first
    return found


def compile_pattern(pattern: str) -> re.Pattern[str]:
    """Compile an output pattern; raise ``ValueError`` if it names no output or others."""
    try:
        compiled = re.compile(pattern, re.MULTILINE)
    except re.error as exc:
        raise ValueError(f"not a valid regular expression: {exc}") from None
    names = set(compiled.groupindex)
    unknown = names - set(Y_NAMES)
    if unknown or not names:
        raise ValueError(
            f"named groups must be among {', '.join(Y_NAMES)}; got {sorted(names) or 'none'}"
        )
    return compiled


def parse_regex(text: str, pattern: re.Pattern[str]) -> dict[str, Any]:
    """For each named group, its value in the last match where it took part."""
    found: dict[str, Any] = {}
    for match in pattern.finditer(text):
        found.update({k: v for k, v in match.groupdict().items() if v is not None})
    return found


def parser_for(fmt: str, pattern: re.Pattern[str] | None = None) -> Parser:
    """The ``text -> {name: value}`` function of output format ``fmt``."""
    if fmt == "json":
        return parse_json
    if fmt == "keyvalue":
        return parse_keyvalue
    if fmt == "regex" and pattern is not None:
        return lambda text: parse_regex(text, pattern)
    raise ValueError(f"unknown output format {fmt!r}")


def read_y(text: str, parse: Parser, source: str) -> NDArray[np.float64]:
    """y read from ``text`` (the content of ``source``), or an ``invalid_output`` failure."""
    try:
        values = parse(text)
    except ValueError as exc:
        raise _invalid(f"{source}: {exc}") from None
    return values_to_y(values, source)


def values_to_y(values: dict[str, Any], source: str) -> NDArray[np.float64]:
    """The four named values of ``values`` as a finite (4,) array, else ``invalid_output``."""
    missing = [name for name in Y_NAMES if name not in values]
    if missing:
        raise _invalid(f"{source}: missing {', '.join(missing)}")
    y = []
    for name in Y_NAMES:
        raw = values[name]
        try:
            if isinstance(raw, bool):
                raise TypeError
            y.append(float(raw))
        except (TypeError, ValueError):
            raise _invalid(f"{source}: {name} = {raw!r} is not a number") from None
    try:
        return checked_output(y)
    except AdapterFailure as exc:
        raise _invalid(f"{source}: {exc.message}") from None
