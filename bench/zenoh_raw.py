"""Baselines of ``altraj bench dispatch``: a raw Zenoh pull queue and process helpers.

The raw queue is the floor of any get/queryable job protocol: a worker's get
carries its previous result (plain JSON, no schema) and is answered, inside the
queryable callback, with the next job; when the queue is empty the query is held
and answered by :meth:`RawQueue.submit`. No leases, no acks, no progress.

Run a raw worker with ``python -m altraj.bench.zenoh_raw --connect ENDPOINT --key KEY``;
it exits when the queue answers ``stop`` (or after a minute without an answer).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence

import zenoh

NOOP_Y = (0.02, 0.1, 0.0, 1.0)  # the constant output of every no-op job
_GET_TIMEOUT_S = 10.0
_GIVE_UP_S = 60.0  # a raw worker exits after this long without an answer
_RETRY_S = 0.05
_STOP = json.dumps({"stop": True}).encode()


def noop(z: Sequence[float]) -> tuple[float, ...]:
    """The no-op exact model: a constant y, whatever z."""
    return NOOP_Y


# -- processes -----------------------------------------------------------------------


# -- the raw queue (orchestrator side) ------------------------------------------------


class RawQueue:
    """A job queue served by one queryable; results arrive in the workers' next get."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.key = key
        self._lock = threading.Lock()
        self._jobs: deque[bytes] = deque()
        self._held: list[zenoh.Query] = []
        self._results = 0
        self._target = 0
        self._reached = threading.Event()
        self._stopping = False
        self._queryable = session.declare_queryable(key, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        payload = query.payload
        if payload is not None and len(payload):
            json.loads(payload.to_bytes())  # the previous job's result
            self._count_result()
        with self._lock:
            if self._jobs:
                answer: bytes | None = self._jobs.popleft()
            elif self._stopping:
                answer = _STOP
            else:
                self._held.append(query)
                answer = None
        if answer is not None:
            query.reply(self.key, answer)
            query.drop()

    def _count_result(self) -> None:
        with self._lock:
            self._results += 1
            if self._results >= self._target:
                self._reached.set()

    def run_batch(self, n: int, timeout_s: float = 120.0) -> float:
        """Queue ``n`` no-op jobs and wait for their results; returns the wall time [s].
        The clock includes encoding the jobs, as the full protocol's includes submitting
        them (the producer's work per job on both sides)."""
        start = time.perf_counter()
        jobs = [
            json.dumps({"id": f"j{i}", "z": [float(i), 0, 0, 0, 0, 0]}).encode() for i in range(n)
        ]
        with self._lock:
            self._target = self._results + n
            self._reached.clear()
            self._jobs.extend(jobs)
            held, self._held = self._held, []
        for query in held:
            self._answer_held(query)
        if not self._reached.wait(timeout_s):
            raise RuntimeError(f"raw queue: {n} results not back within {timeout_s:g} s")
        return time.perf_counter() - start

    def _answer_held(self, query: zenoh.Query) -> None:
        with self._lock:
            if self._jobs:
                answer = self._jobs.popleft()
            else:
                self._held.append(query)
                return
        query.reply(self.key, answer)
        query.drop()

    def close(self) -> None:
        """Answer ``stop`` to held and future pulls (workers exit), then undeclare."""
        with self._lock:
            self._stopping = True
            held, self._held = self._held, []
        for query in held:
            query.reply(self.key, _STOP)
            query.drop()
        time.sleep(0.2)  # let the workers' last gets be answered "stop"
        self._queryable.undeclare()


# -- the raw worker -------------------------------------------------------------------


def raw_worker(endpoint: str, key: str) -> int:
    """Pull, compute :func:`noop`, carry the result in the next pull; until ``stop``."""
    from altraj.common.session import client_transport, open_session

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    session = open_session(client_transport((endpoint,)))
    try:
        result = b""
        last_answer = time.monotonic()
        while time.monotonic() - last_answer < _GIVE_UP_S:
            message = _one_get(session, key, result)
            if message is None:  # no queue declared yet (or any more)
                time.sleep(_RETRY_S)
                continue
            if message.get("stop"):
                return 0
            last_answer = time.monotonic()
            result = json.dumps({"id": message["id"], "y": noop(message["z"])}).encode()
        return 1
    finally:
        session.close()


def _one_get(session: zenoh.Session, key: str, payload: bytes) -> dict | None:
    for reply in session.get(key, payload=payload, timeout=_GET_TIMEOUT_S):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
    return None


def main(argv: list[str] | None = None) -> int:
    """``python -m altraj.bench.zenoh_raw --connect ENDPOINT --key KEY``: one raw worker."""
    parser = argparse.ArgumentParser(description="a raw Zenoh queue worker (benchmark)")
    parser.add_argument("--connect", required=True)
    parser.add_argument("--key", required=True)
    args = parser.parse_args(argv)
    return raw_worker(args.connect, args.key)


if __name__ == "__main__":
    raise SystemExit(main())
