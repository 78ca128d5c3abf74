"""A standalone Zenoh router process for the fault tests (no zenohd needed).

``python router.py ENDPOINT`` opens a router session listening on ENDPOINT with
altraj's settings (:func:`altraj.common.session.router_transport`), prints ``READY`` and
serves until SIGTERM/SIGINT (or a SIGKILL, which is the point). The same router as
``altraj bench faults`` uses (:func:`altraj.bench.fault_scenarios.router_main`).
"""

from __future__ import annotations

import sys

from altraj.bench.fault_scenarios import router_main

if __name__ == "__main__":
    raise SystemExit(router_main(sys.argv[1]))
