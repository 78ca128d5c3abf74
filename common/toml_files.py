"""Reading the TOML files named on a command line (``--acl``, ``--adapter-config``)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from altraj.common.errors import UserError


def read_toml(path: Path, option: str, error: type[UserError] = UserError) -> dict[str, Any]:
    """The table of the TOML file ``path`` given to ``option``, or ``error`` in one line
    naming the option and the file (missing, unreadable, not TOML)."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{option} {path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise error(f"{option} {path}: cannot read it as TOML: {exc}") from None
