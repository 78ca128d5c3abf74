"""The failure classes of one exact evaluation, shared by the worker, the wire messages
and the orchestrator (so that :mod:`altraj.common` never imports the worker).

* ``transient``: retry elsewhere (timeout, node problem, licence);
* ``permanent``: this point cannot be computed (divergence, out of domain);
* ``invalid_output``: the code ran but its output is unusable (parse error,
  NaN/inf, wrong shape).
"""

from __future__ import annotations

from enum import StrEnum


class FailureClass(StrEnum):
    TRANSIENT = "transient"
    PERMANENT = "permanent"
    INVALID_OUTPUT = "invalid_output"
