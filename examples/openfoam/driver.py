"""CFD-in-the-loop exact model: the representative vehicle with its forebody-ramp
pressure computed by OpenFOAM instead of oblique-shock theory.

Run by the command adapter in a job's work directory (examples/openfoam/adapter.toml)::

    python driver.py PARAMS_FILE RESULTS_FILE [PREVIOUS_DIR]

The work directory holds the case (examples/openfoam/case) with
``system/caseParameters`` rendered from the job's Mach number and angle of attack.
The driver

1. checks z against the model's domain (outside: ``fail`` marker -> permanent);
2. runs ``blockMesh`` and ``rhoCentralFoam`` (inviscid, non-dimensional: p1 = 1),
   logs in ``log.blockMesh`` and ``log.rhoCentralFoam``; the case writes a checkpoint
   at each third of the run (``purgeWrite 1`` keeps the latest). With PREVIOUS_DIR
   (the adapter's ``$previous_dir``: the earlier attempt's case, e.g. killed at its
   timeout) the mesh, the latest checkpoint and the ramp pressure history are copied
   from there and the solver restarts from that time (``startFrom latestTime``);
3. reads the area-averaged pressure on the rear half of the ramp over the last
   fifth of the run: its mean is p2/p1, its relative spread the unsteadiness; above
   :data:`MAX_UNSTEADINESS` the run has not converged (``fail`` marker);
4. writes ``ramp.json`` (the CFD quantity and the oblique-shock theory's, for
   inspection and tests) and RESULTS_FILE = y of the representative model with that
   ramp pressure ratio (``RepresentativeModel.evaluate_point(z,
   ramp_pressure_ratio=...)``: the ramp panel pressure and the inlet's station-1 state
   and capture then follow the CFD shock). A ratio no shock can have is a ``fail``.

Exit status 75 (EX_TEMPFAIL) means OpenFOAM is not installed on this node: the
adapter configuration lists it as transient, so the job is retried elsewhere.

For the restart demonstration (docs/adapters.md), ``ALTRAJ_EXAMPLE_STALL=<job id>``
makes the first attempt of that job stall after its second checkpoint, as a hung
node would, so that the adapter's timeout kills it and the retry restarts.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from altraj.common.domain import Y_NAMES, OutOfDomainError
from altraj.worker.adapters.casefiles import read_dakota_parameters
from altraj.worker.models import gasdynamics as gd
from altraj.worker.models.representative import RepresentativeModel

EX_TEMPFAIL = 75
MAX_UNSTEADINESS = 0.02  # relative std of the ramp pressure over the averaging window
WINDOW = 0.2  # the last fifth of the run is averaged
HISTORY = Path("postProcessing/rampPressure")  # <start time>/surfaceFieldValue.dat
STALL_ENV = "ALTRAJ_EXAMPLE_STALL"


class CaseFailed(Exception):
    """This point cannot be computed: the message goes into the ``fail`` marker."""


def run_tool(tool: str) -> None:
    """Run one OpenFOAM application in the case, its log in ``log.<tool>``."""
    with open(f"log.{tool}", "wb") as log:
        status = subprocess.run([tool], stdout=log, stderr=subprocess.STDOUT).returncode
    if status != 0:
        raise CaseFailed(f"{tool} failed with exit status {status}; see log.{tool}")


def _times(case: Path) -> list[tuple[float, Path]]:
    """The case's time directories other than 0, (time, path), in increasing time."""
    found = []
    for path in case.iterdir():
        try:
            t = float(path.name)
        except ValueError:
            continue
        if t > 0 and path.is_dir():
            found.append((t, path))
    return sorted(found)


def restart_from(previous: Path) -> float | None:
    """Copy the mesh, the latest checkpoint and the pressure history of an earlier
    attempt's case into this one and make the solver start there; its time, or None
    when the earlier attempt left no checkpoint (then the run starts from scratch)."""
    checkpoints = _times(previous)
    mesh = previous / "constant" / "polyMesh"
    if not checkpoints or not mesh.is_dir():
        return None
    t, latest = checkpoints[-1]
    shutil.copytree(mesh, Path("constant/polyMesh"), dirs_exist_ok=True)
    shutil.copytree(latest, Path(latest.name))
    if (previous / HISTORY).is_dir():
        shutil.copytree(previous / HISTORY, HISTORY, dirs_exist_ok=True)
    control = Path("system/controlDict")
    text = control.read_text()
    control.write_text(text.replace("startFrom       startTime;", "startFrom       latestTime;"))
    return t


def ramp_pressure_ratio(history: Path = HISTORY) -> tuple[float, float]:
    """(p2/p1, relative spread) of the ramp pressure over the last :data:`WINDOW` of time,
    from the history files of this run and of the runs it restarted from (each written
    by a run from its start time on; a later run overrides an earlier one)."""
    pieces: list[np.ndarray] = []
    starts = sorted((float(d.name), d) for d in history.glob("*") if d.is_dir())
    for start, path in starts:
        try:
            data = np.loadtxt(path / "surfaceFieldValue.dat", comments="#", ndmin=2)
        except (OSError, ValueError) as exc:
            raise CaseFailed(f"unreadable ramp pressure history {path}: {exc}") from None
        pieces = [piece[piece[:, 0] <= start] for piece in pieces] + [data]
    if not pieces:
        raise CaseFailed(f"no ramp pressure history in {history}")
    data = np.vstack(pieces)
    t, p = data[:, 0], data[:, 1]
    last = p[t >= (1.0 - WINDOW) * t[-1]]
    mean = float(last.mean())
    return mean, float(last.std() / mean)


def theory_pressure_ratio(model: RepresentativeModel, z: np.ndarray) -> float:
    """p2/p1 of the ramp's oblique shock (deflection = ramp angle + alpha) [NACA1135]."""
    deflection = model.vehicle.ramp_angle_rad + math.radians(z[2])
    return gd.oblique_shock(float(z[1]), deflection).pressure_ratio


def exact_outputs(model: RepresentativeModel, z: np.ndarray, pressure_ratio: float) -> list:
    """y of the representative model with its ramp pressure ratio replaced by the CFD one."""
    try:
        return model.evaluate_point(z, ramp_pressure_ratio=pressure_ratio).tolist()
    except ValueError as exc:  # a ratio no shock at this Mach number has
        raise CaseFailed(f"unusable ramp pressure ratio: {exc}") from None


def stall_after_second_checkpoint() -> None:
    """Run the solver to two thirds of its end time (its second checkpoint), then hang:
    the demonstration of a restart (the adapter's timeout kills this attempt)."""
    control = Path("system/controlDict")
    text = control.read_text()
    control.write_text(text.replace("endTime         #eval{", "endTime         #eval{ 2.0 / 3.0 *"))
    run_tool("rhoCentralFoam")
    print("stalling (ALTRAJ_EXAMPLE_STALL): waiting for the timeout", flush=True)
    time.sleep(3600)


def main(params_file: str, results_file: str, previous_dir: str = "") -> int:
    z, job_id = read_dakota_parameters(Path(params_file).read_text())
    if shutil.which("blockMesh") is None or shutil.which("rhoCentralFoam") is None:
        print("OpenFOAM (blockMesh, rhoCentralFoam) is not on PATH", file=sys.stderr)
        return EX_TEMPFAIL
    os.environ.setdefault("WM_PROJECT_DIR", "/usr/share/openfoam")
    model = RepresentativeModel()
    try:
        model.check(tuple(z))
        restarted = restart_from(Path(previous_dir)) if previous_dir else None
        if restarted is None:
            run_tool("blockMesh")
        if restarted is None and os.environ.get(STALL_ENV) == job_id:
            stall_after_second_checkpoint()
        run_tool("rhoCentralFoam")
        ratio, unsteadiness = ramp_pressure_ratio()
        ramp = {
            "pressure_ratio": ratio,
            "unsteadiness": unsteadiness,
            "theory": theory_pressure_ratio(model, z),
            "restarted_from_time": restarted,
            "restarted_from": previous_dir if restarted is not None else None,
        }
        Path("ramp.json").write_text(json.dumps(ramp) + "\n")
        if unsteadiness > MAX_UNSTEADINESS:
            raise CaseFailed(f"not converged: ramp pressure varies by {unsteadiness:.1%}")
        y = exact_outputs(model, z, ratio)
    except (CaseFailed, OutOfDomainError) as exc:
        Path("fail").write_text(f"{exc}\n")
        print(exc, file=sys.stderr)
        return 1
    diagnostics = {"ramp_pressure_ratio": ratio, "unsteadiness": unsteadiness}
    if restarted is not None:
        diagnostics["restarted_from_time"] = restarted
    results = dict(zip(Y_NAMES, y, strict=True)) | diagnostics
    Path(results_file).write_text(json.dumps(results) + "\n")
    print(
        f"ramp p2/p1 = {ratio:.6g} (theory {ramp['theory']:.6g}, "
        f"unsteadiness {unsteadiness:.2%}); y = {y}"
    )
    return 0


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit(f"usage: {sys.argv[0]} PARAMS_FILE RESULTS_FILE [PREVIOUS_DIR]")
    sys.exit(main(*sys.argv[1:]))
