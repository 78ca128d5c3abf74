"""Helpers and fixtures of the fuzz tests: a dispatcher served on 127.0.0.1 for a whole module."""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "zenoh"))
from zenoh_cluster import free_endpoint

from altraj.common.keys import StudyKeys
from altraj.common.session import client_transport, open_session, router_transport
from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig
from altraj.orchestrator.evaluator import EvaluationResult

KEYS = StudyKeys("fuzz")


class _Records(logging.Handler):
    """Keeps the dispatcher's log records."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)

    def messages(self) -> list[str]:
        return [r.getMessage() for r in self.records]


@dataclass
class Target:
    """The running dispatcher, the attacker's session and what the dispatcher logged."""

    dispatcher: Dispatcher
    client: zenoh.Session
    recorded: list[EvaluationResult]
    log: _Records


@pytest.fixture(scope="module")
def target() -> Iterator[Target]:
    endpoint = free_endpoint()
    router = open_session(router_transport((endpoint,)))
    recorded: list[EvaluationResult] = []
    dispatcher = Dispatcher(
        router, KEYS.study, record=recorded.extend, config=DispatcherConfig(hold_s=0.0)
    )
    for i in range(3):  # not the z of the fuzzed results: none of them can be accepted
        dispatcher.submit(f"j{i}", [9.0] * 6)
    handler = _Records()
    logger = logging.getLogger("altraj.dispatcher")
    logger.addHandler(handler)
    dispatcher.start()
    client = open_session(client_transport((endpoint,)))
    try:
        yield Target(dispatcher, client, recorded, handler)
    finally:
        client.close()
        dispatcher.close()
        router.close()
        logger.removeHandler(handler)


def ask(target: Target, key: str, payload: bytes) -> tuple[list[bytes], list[str]]:
    """One get: the ok payloads and the error reasons of its replies."""
    ok, err = [], []
    for reply in target.client.get(key, payload=payload, timeout=5.0):
        if reply.ok is not None:
            ok.append(reply.ok.payload.to_bytes())
        else:
            err.append(reply.err.payload.to_bytes().decode("utf-8", "replace"))
    return ok, err
