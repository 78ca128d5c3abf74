"""common.session.undeclare: retried while zenoh-python says "Already borrowed" (another
thread holds the object for a moment), any other error raised at once."""

import pytest

from altraj.common.session import undeclare


class Entity:
    def __init__(self, failures: int, message: str = "Already borrowed") -> None:
        self.failures, self.message, self.calls = failures, message, 0

    def undeclare(self) -> None:
        self.calls += 1
        if self.calls <= self.failures:
            raise RuntimeError(self.message)


def test_a_borrowed_entity_is_undeclared_once_free() -> None:
    entity = Entity(failures=3)
    undeclare(entity, wait_s=0.0)
    assert entity.calls == 4


def test_other_errors_are_not_retried() -> None:
    entity = Entity(failures=1, message="session closed")
    with pytest.raises(RuntimeError, match="session closed"):
        undeclare(entity, wait_s=0.0)
    assert entity.calls == 1


def test_a_borrow_that_never_ends_is_raised_after_the_attempts() -> None:
    entity = Entity(failures=10**6)
    with pytest.raises(RuntimeError, match="borrowed"):
        undeclare(entity, attempts=5, wait_s=0.0)
    assert entity.calls == 5
