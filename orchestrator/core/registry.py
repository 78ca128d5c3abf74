"""Name -> class registries for the loop's pluggable pieces (Emukit ``core/loop`` style).

The study loop never switches on a configured string: it asks a registry for the
class of that name (an infill strategy, a stop rule, a model-update policy) and
calls its interface. A user adds a piece by subclassing the base and decorating it,

    @STRATEGIES.register("mine")
    class MyStrategy(InfillStrategy): ...

before the configuration is loaded (an importable plugin module is enough); the
config's validators look the name up here, so a typo names the known choices.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """Classes of one kind (``kind``, e.g. "infill strategy") by name, in registration order."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._classes: dict[str, type[T]] = {}

    def register(self, name: str) -> Callable[[type[T]], type[T]]:
        """Class decorator: register the class under ``name`` and set its ``name``
        attribute. Raises ValueError if the name is taken by another class or is not a
        plain word (``+`` composes stop rules)."""
        if not name or "+" in name or name != name.strip():
            raise ValueError(f"{self.kind} name {name!r}: need a non-empty word without '+'")

        def decorate(cls: type[T]) -> type[T]:
            known = self._classes.get(name)
            if known is not None and known is not cls:
                raise ValueError(f"{self.kind} {name!r} is already registered by {known!r}")
            cls.name = name  # type: ignore[attr-defined]
            self._classes[name] = cls
            return cls

        return decorate

    def get(self, name: str) -> type[T]:
        """The class registered as ``name``; ValueError naming the known ones otherwise."""
        try:
            return self._classes[name]
        except KeyError:
            raise ValueError(
                f"unknown {self.kind} {name!r}; known: {', '.join(self.names())}"
            ) from None

    def names(self) -> tuple[str, ...]:
        return tuple(self._classes)

    def __contains__(self, name: object) -> bool:
        return name in self._classes
