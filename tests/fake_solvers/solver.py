"""A stand-in for an external CFD code, misbehaving on request.

Usage: ``solver.py MODE PARAMS_FILE``. It reads z from the Dakota-style parameters
file, computes y = (0.01 M, 0.1 alpha, 0.001 delta, 100 far) and then, by MODE:

ok-json      writes results.json           ok-keyvalue  writes results.txt (Dakota order)
ok-stdout    prints y on stdout             exit-3       prints a message, exits 3
hang         forks a SIGTERM-ignoring child, writes both pids to pids.txt, sleeps
garbage      writes non-JSON to results.json
nan          writes CL = NaN                nothing      writes no results at all
fail-marker  writes the 'fail' marker file  dakota-fail  results.txt says 'FAIL'
truncated    writes half of results.json    partial      writes results.json without Cm
stray        leaves a background child running and exits 0 after writing results
huge-cd      writes a finite but absurd CD = 1e30 (and a diagnostic key)
slow         appends "start PID TAG" to $FAKE_SOLVER_LOG, sleeps $FAKE_SOLVER_SLEEP_S
             seconds, writes results.json, then appends "done PID TAG" (TAG is
             $FAKE_SOLVER_TAG, e.g. the job id and attempt): a killed run never says done
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

CHILD_IGNORING_TERM = (
    "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"
)


def outputs(params: Path) -> dict[str, float]:
    """y from the Dakota parameters file (read by hand: an external code knows no altraj)."""
    z = {name: value for value, name in (line.split() for line in params.open())}
    mach, alpha, delta, far = (float(z[k]) for k in ("mach", "alpha", "delta", "far"))
    return {"CD": 0.01 * mach, "CL": 0.1 * alpha, "Cm": 0.001 * delta, "mdot_air": 100.0 * far}


def spawn_child() -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-c", CHILD_IGNORING_TERM])


def main(mode: str, params: Path) -> int:
    y = outputs(params)
    text = json.dumps(y)
    print(f"fake solver: mode {mode}")
    if mode == "ok-json":
        Path("results.json").write_text(text)
    elif mode == "ok-keyvalue":
        Path("results.txt").write_text("".join(f"{v:.17g} {k}\n" for k, v in y.items()))
    elif mode == "ok-stdout":
        print(" ".join(f"{k}={v!r}" for k, v in y.items()))
    elif mode == "exit-3":
        print("fake solver: diverged", file=sys.stderr)
        return 3
    elif mode == "hang":
        child = spawn_child()
        Path("pids.txt").write_text(f"{os.getpid()} {child.pid}\n")
        time.sleep(60)
    elif mode == "garbage":
        Path("results.json").write_text("Segmentation fault (core dumped)\n")
    elif mode == "nan":
        Path("results.json").write_text(json.dumps(y | {"CL": float("nan")}))
    elif mode == "fail-marker":
        Path("fail").write_text("shock detached: no converged solution\n")
        Path("results.json").write_text(text)
    elif mode == "dakota-fail":
        Path("results.txt").write_text("FAIL\n")
    elif mode == "truncated":
        Path("results.json").write_text(text[: len(text) // 2])
    elif mode == "partial":
        Path("results.json").write_text(json.dumps({k: v for k, v in y.items() if k != "Cm"}))
    elif mode == "stray":
        Path("pids.txt").write_text(f"{os.getpid()} {spawn_child().pid}\n")
        Path("results.json").write_text(text)
    elif mode == "slow":
        log = Path(os.environ["FAKE_SOLVER_LOG"])
        tag = os.environ.get("FAKE_SOLVER_TAG", "")
        with log.open("a") as f:
            f.write(f"start {os.getpid()} {tag}\n")
        time.sleep(float(os.environ["FAKE_SOLVER_SLEEP_S"]))
        Path("results.json").write_text(text)
        with log.open("a") as f:
            f.write(f"done {os.getpid()} {tag}\n")
    elif mode == "huge-cd":
        Path("results.json").write_text(json.dumps(y | {"CD": 1e30, "residual": 3e-5}))
    elif mode != "nothing":
        print(f"unknown mode {mode}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], Path(sys.argv[2])))
