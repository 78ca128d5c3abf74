"""Zenoh key expressions of one study, all under ``altraj/<study>/``.

See docs/protocol.md for what travels on each key. Study and worker names become
key chunks, so they are restricted to characters that carry no meaning for
Zenoh (no ``/``, ``*``, ``$``, ``?``, ``#``): a bad name is refused with one
clear line instead of silently matching other studies.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property

from altraj.common.errors import UserError

PREFIX = "altraj"
NAME_PATTERN = r"[A-Za-z0-9_.:-]{1,128}"
_NAME_RE = re.compile(rf"^{NAME_PATTERN}$")


class InvalidNameError(UserError, ValueError):
    """A study or worker name that cannot be used as a key chunk."""


def check_name(what: str, name: str) -> str:
    """Return ``name`` if it is a valid key chunk, else raise :class:`InvalidNameError`."""
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise InvalidNameError(
            f"invalid {what} name {name!r}: use 1-128 characters among letters, digits "
            "and _ . : - (no slashes, spaces or wildcards)"
        )
    return name


@dataclass(frozen=True)
class StudyKeys:
    """Every key expression of one study. The fixed ones are built once per instance
    (``cached_property``: the results key is used for every job on both sides)."""

    study: str

    def __post_init__(self) -> None:
        check_name("study", self.study)

    @cached_property
    def root(self) -> str:
        return f"{PREFIX}/{self.study}"

    @cached_property
    def jobs(self) -> str:
        """Queryable (orchestrator): workers pull jobs with a get."""
        return f"{self.root}/jobs"

    @cached_property
    def results(self) -> str:
        """Queryable (orchestrator): workers submit results with a get, answered by an ack."""
        return f"{self.root}/results"

    @cached_property
    def progress(self) -> str:
        """Pub/sub (orchestrator publishes): progress events, loss tolerated."""
        return f"{self.root}/progress"

    @cached_property
    def finished(self) -> str:
        """Pub/sub (orchestrator puts, workers subscribe): the study's end, one message.

        Its own key so that a worker, which needs only this, is not sent every
        progress event (three per job) just to wait for the last one."""
        return f"{self.root}/finished"

    @cached_property
    def status(self) -> str:
        """Queryable (orchestrator): the current status snapshot."""
        return f"{self.root}/status"

    @cached_property
    def control(self) -> str:
        """Queryable (orchestrator): pause / resume / stop."""
        return f"{self.root}/control"

    @cached_property
    def leases(self) -> str:
        """Queryable (orchestrator): a worker checks that its running job's lease is live."""
        return f"{self.root}/leases"

    def cancel(self, worker_id: str) -> str:
        """Pub/sub (orchestrator puts, one worker subscribes): its leases revoked."""
        return f"{self.root}/cancel/{check_name('worker', worker_id)}"

    @cached_property
    def orchestrator(self) -> str:
        """Liveliness token of the orchestrator serving this study (one at a time)."""
        return f"{self.root}/orchestrator"

    @cached_property
    def workers(self) -> str:
        """Liveliness pattern matching every worker token of this study."""
        return f"{self.root}/workers/*"

    def worker(self, worker_id: str) -> str:
        """Liveliness token of one worker."""
        return f"{self.root}/workers/{check_name('worker', worker_id)}"

    def worker_id_of(self, key: str) -> str | None:
        """The worker id of a worker token key, or None if ``key`` is not one."""
        head = f"{self.root}/workers/"
        if not key.startswith(head):
            return None
        rest = key[len(head) :]
        return rest if _NAME_RE.match(rest) else None
