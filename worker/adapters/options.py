"""Validation of an adapter's options (the ``[adapter]`` table of the user's TOML file).

Each configurable adapter describes its options with a pydantic model; a wrong
value becomes one :class:`AdapterConfigError` line naming the field, which the
command line prints without a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from altraj.common.errors import UserError


class AdapterConfigError(UserError, ValueError):
    """An adapter option is wrong; the message names the field in one line."""


class AdapterOptions(BaseModel):
    """Base of every adapter's options: unknown keys are errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class FileOptions(AdapterOptions):
    """Options of an adapter that names files: relative paths are taken from ``base_dir``.

    ``base_dir`` defaults to the worker's current directory; a worker that loaded the
    options from a TOML file should set it to that file's directory.
    """

    base_dir: Path = Field(default_factory=Path.cwd)

    def resolve(self, path: str | Path) -> Path:
        """``path`` made absolute against ``base_dir``."""
        return self.base_dir / Path(path).expanduser()


OptionsT = TypeVar("OptionsT", bound=AdapterOptions)


def parse_options(model: type[OptionsT], options: dict[str, Any], adapter: str) -> OptionsT:
    """Validate ``options`` into ``model`` or raise a one-line :class:`AdapterConfigError`."""
    try:
        return model.model_validate(options)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        raise config_error(adapter, where, msg + more) from None


def config_error(adapter: str, where: str, message: str) -> AdapterConfigError:
    """The one-line error for option ``where`` (dotted, may be empty) of ``adapter``."""
    field = f"{where}: " if where else ""
    return AdapterConfigError(f"adapter {adapter!r}: {field}{message}")
