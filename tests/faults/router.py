"""A standalone Zenoh router process for the fault tests (no zenohd needed).

``python router.py ENDPOINT`` opens a router session listening on ENDPOINT with
altraj's settings (:func:`altraj.common.session.router_transport`), prints ``READY`` and
serves until SIGTERM/SIGINT (or a SIGKILL, which is the point).
"""

from __future__ import annotations

import signal
import sys
import threading

from altraj.common.session import open_session, router_transport


def main() -> int:
    """Serve as a router on ``sys.argv[1]`` until a stop signal."""
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda _signum, _frame: stop.set())
    session = open_session(router_transport((sys.argv[1],)))
    try:
        print("READY", flush=True)
        stop.wait()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
