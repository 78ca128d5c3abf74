"""The external-command adapter: run a CFD code (or any program) once per job.

For each job it creates ``<workdir_root>/<job_id>-a<attempt>/``, copies the case
skeleton into it, renders the input templates and (optionally) a Dakota-style
parameters file, runs the command in its own process group with a wall-clock
timeout, and reads y from a JSON file, a key-value file or a regex over a log.

Outcomes, checked in this order (docs/adapters.md):

0. cancelled (the orchestrator revoked the lease, :meth:`CommandAdapter.cancel`): the
   process group is killed, the work directory deleted, :class:`JobCancelled` raised;

1. timeout: the whole process group is killed -> ``transient``;
2. the code's ``fail`` marker file exists (or the results file starts with
   ``fail``, Dakota's convention) -> ``fail_class`` (default ``permanent``);
3. non-zero exit status: listed in ``transient_exit_codes`` -> ``transient``,
   else ``nonzero_exit_class`` (default ``permanent``: a deterministic solver that
   crashed on this input would crash again; list the codes your scheduler or
   licence manager uses for "try again" instead);
4. the output missing, truncated, incomplete or non-finite -> ``invalid_output``.

The work directory is kept after a failure and, if ``keep_successful``, after a
success; every failure carries the last lines of stdout and stderr.
"""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import threading
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, model_validator

from altraj.common.domain import N_Z, Y_NAMES
from altraj.worker.adapters import casefiles
from altraj.worker.adapters.base import (
    AdapterFailure,
    FailureClass,
    JobCancelled,
    Outputs,
    clean_diagnostics,
)
from altraj.worker.adapters.cancel import CancelSwitch
from altraj.worker.adapters.options import AdapterOptions, FileOptions, config_error, parse_options
from altraj.worker.adapters.outputs import compile_pattern, parse_json, parser_for, read_y
from altraj.worker.adapters.process import Completed, run_in_group, tail_lines

NAME = "command"


class TemplateFile(AdapterOptions):
    """An input file rendered for every job."""

    source: Path = Field(description="template file (relative to base_dir)")
    target: str | None = Field(
        None, description="path in the work dir; default: source's name minus '.template'"
    )

    @property
    def target_path(self) -> str:
        return self.target or self.source.name.removesuffix(".template")


class OutputSpec(AdapterOptions):
    """Where and how y is read once the command has exited."""

    format: Literal["json", "keyvalue", "regex"]
    file: str | None = Field(
        None, description="relative to the work dir; for 'regex' default: stdout.log"
    )
    pattern: str | None = Field(None, description="for 'regex': named groups CD, CL, Cm, mdot_air")

    @model_validator(mode="after")
    def _complete(self) -> OutputSpec:
        if self.format == "regex":
            if self.pattern is None:
                raise ValueError("format 'regex' needs a pattern")
            compile_pattern(self.pattern)
        else:
            if self.file is None:
                raise ValueError(f"format {self.format!r} needs a file")
            if self.pattern is not None:
                raise ValueError("pattern applies to format 'regex' only")
        return self

    @property
    def source(self) -> str:
        return self.file or casefiles.STDOUT_NAME


class CommandOptions(FileOptions):
    """The ``[adapter]`` table of the command adapter (see docs/adapters.md)."""

    command: list[str] | str = Field(
        description="argv list (a string is split like a shell would), or one shell string"
    )
    shell: bool = False
    output: OutputSpec
    workdir_root: Path = Path("altraj-runs")
    case_dir: Path | None = None
    templates: list[TemplateFile] = Field(default_factory=list)
    parameters_file: str | None = Field(None, description="Dakota-style file in the work dir")
    env: dict[str, str] = Field(default_factory=dict)
    cwd: str = Field(".", description="where the command runs, relative to the work dir")
    timeout_s: float | None = Field(None, gt=0)
    kill_grace_s: float = Field(5.0, ge=0)
    fail_marker: str | None = "fail"
    fail_class: FailureClass = FailureClass.PERMANENT
    nonzero_exit_class: FailureClass = FailureClass.PERMANENT
    transient_exit_codes: list[int] = Field(default_factory=list)
    keep_successful: bool = False
    keep_max_age_h: float | None = Field(None, gt=0, description="delete kept dirs older")
    keep_max_gb: float | None = Field(None, gt=0, description="cap on kept dirs, oldest go")
    log_tail_lines: int = Field(50, ge=0)

    @model_validator(mode="after")
    def _command_shape(self) -> CommandOptions:
        if self.shell and not isinstance(self.command, str):
            raise ValueError("command: must be one string when shell = true")
        if not self.command:
            raise ValueError("command: must not be empty")
        return self

    @property
    def argv(self) -> list[str] | str:
        """The command as Popen takes it: one string for a shell, else a list."""
        if self.shell or isinstance(self.command, list):
            return self.command
        return shlex.split(self.command)


def _exit_description(returncode: int) -> str:
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit status {returncode}"


class CommandAdapter:
    """Evaluates z by running an external command in a fresh work directory."""

    name = NAME

    def __init__(self, options: CommandOptions, cores: int = 1) -> None:
        self.options = options
        self.cores = cores
        self._switch = CancelSwitch()
        self._root = options.resolve(os.path.expandvars(options.workdir_root))
        self._case_dir = self._checked_case_dir()
        self._templates = self._checked_templates()
        self._check_strings()
        self._parse = parser_for(
            options.output.format,
            compile_pattern(options.output.pattern) if options.output.pattern else None,
        )

    # -- construction-time checks: every mistake here is one config-error line ---------

    def _checked_case_dir(self) -> Path | None:
        if self.options.case_dir is None:
            return None
        case_dir = self.options.resolve(self.options.case_dir)
        if not case_dir.is_dir():
            raise config_error(NAME, "case_dir", f"{case_dir} is not a directory")
        return case_dir

    def _checked_templates(self) -> list[tuple[str, str]]:
        """(target, text) of every template, read once and checked."""
        loaded = []
        for i, spec in enumerate(self.options.templates):
            path = self.options.resolve(spec.source)
            try:
                text = path.read_text()
                casefiles.check_template(text)
            except (OSError, ValueError) as exc:
                raise config_error(NAME, f"templates.{i}.source", f"{path}: {exc}") from None
            loaded.append((spec.target_path, text))
        return loaded

    def _check_strings(self) -> None:
        argv = self.options.argv
        if isinstance(argv, str):
            self._check_string("command", argv)
        else:
            for i, arg in enumerate(argv):
                self._check_string(f"command.{i}", arg)
            program = argv[0]
            if "$" not in program and "/" not in program and shutil.which(program) is None:
                raise config_error(NAME, "command.0", f"{program!r} is not on PATH")
        for key, value in self.options.env.items():
            self._check_string(f"env.{key}", value)

    @staticmethod
    def _check_string(where: str, text: str) -> None:
        try:
            casefiles.check_template(text)
        except ValueError as exc:
            raise config_error(NAME, where, str(exc)) from None

    # -- one evaluation ---------------------------------------------------------------

    def evaluate(self, z: NDArray[np.float64], *, job_id: str, attempt: int) -> Outputs:
        """Run the command for z; y (4,) with the results file's extra keys as
        diagnostics, or :class:`AdapterFailure`."""
        z = np.asarray(z, dtype=float).reshape(-1)
        if z.shape != (N_Z,):
            raise AdapterFailure(FailureClass.PERMANENT, f"z must have {N_Z} values, got {z.size}")
        try:
            previous = casefiles.previous_workdir(self._root, job_id, attempt)
            workdir = casefiles.fresh_workdir(self._root, job_id, attempt, self._case_dir)
            fields = casefiles.template_fields(
                z,
                job_id=job_id,
                attempt=attempt,
                workdir=workdir,
                base_dir=self.options.base_dir,
                previous_dir=previous,
                cores=self.cores,
            )
            self._write_inputs(workdir, z, job_id, fields)
        except OSError as exc:
            raise AdapterFailure(
                FailureClass.TRANSIENT, f"cannot prepare the work directory: {exc}"
            ) from exc
        try:
            with self._switch.running(job_id) as cancelled:
                y = self._run(workdir, fields, cancelled)
        except JobCancelled:
            shutil.rmtree(workdir, ignore_errors=True)  # nobody wants this run's files
            raise
        finally:
            self._prune_kept(workdir)
        if not self.options.keep_successful:
            shutil.rmtree(workdir, ignore_errors=True)
        return y

    def cancel(self, job_id: str) -> None:
        """Stop the run of ``job_id`` (from another thread): its process group is
        killed within ``kill_grace_s`` and :meth:`evaluate` raises :class:`JobCancelled`."""
        self._switch.cancel(job_id)

    def _prune_kept(self, current: Path) -> None:
        """The cleanup policy of kept job directories (``keep_max_age_h``,
        ``keep_max_gb``): never the current job's, oldest first."""
        opts = self.options
        if opts.keep_max_age_h is None and opts.keep_max_gb is None:
            return
        max_age_s = None if opts.keep_max_age_h is None else 3600.0 * opts.keep_max_age_h
        max_bytes = None if opts.keep_max_gb is None else opts.keep_max_gb * 1e9
        casefiles.prune_workdirs(self._root, keep=current, max_age_s=max_age_s, max_bytes=max_bytes)

    def _write_inputs(
        self, workdir: Path, z: NDArray[np.float64], job_id: str, fields: dict[str, str]
    ) -> None:
        for target, text in self._templates:
            casefiles.write_file(workdir, target, casefiles.render(text, fields))
        if self.options.parameters_file:
            params = casefiles.dakota_parameters(z, eval_id=job_id)
            casefiles.write_file(workdir, self.options.parameters_file, params)
        (workdir / self.options.cwd).mkdir(parents=True, exist_ok=True)

    def _run(self, workdir: Path, fields: dict[str, str], cancel: threading.Event) -> Outputs:
        opts = self.options
        argv = opts.argv
        command = (
            casefiles.render(argv, fields)
            if isinstance(argv, str)
            else [casefiles.render(a, fields) for a in argv]
        )
        env = os.environ | {k: casefiles.render(v, fields) for k, v in opts.env.items()}
        stdout, stderr = workdir / casefiles.STDOUT_NAME, workdir / casefiles.STDERR_NAME
        try:
            completed = run_in_group(
                command,
                cwd=workdir / opts.cwd,
                env=env,
                stdout_path=stdout,
                stderr_path=stderr,
                timeout_s=opts.timeout_s,
                grace_s=opts.kill_grace_s,
                shell=opts.shell,
                cancel=cancel,
            )
        except OSError as exc:
            message = f"cannot start the command: {exc}"
            raise AdapterFailure(FailureClass.TRANSIENT, message) from exc
        if completed.cancelled:
            raise JobCancelled(f"cancelled after {completed.wall_s:.3g} s; its group was killed")
        tail = self._log_tail(stdout, stderr)
        self._check_completion(workdir, completed, tail)
        try:
            y = read_y(self._read_output(workdir), self._parse, opts.output.source)
        except AdapterFailure as exc:
            exc.log_tail = tail
            raise
        return Outputs(y, clean_diagnostics(self._diagnostics(workdir)))

    def _check_completion(self, workdir: Path, completed: Completed, tail: str) -> None:
        """Raise the failure the run ended in, if any (timeout, fail marker, exit status)."""
        opts = self.options
        if completed.timed_out:
            raise AdapterFailure(
                FailureClass.TRANSIENT,
                f"timed out after {opts.timeout_s:g} s; its process group was killed",
                tail,
            )
        reason = self._fail_reason(workdir)
        if reason is not None:
            message = f"the code marked this point failed: {reason}"
            raise AdapterFailure(opts.fail_class, message, tail)
        rc = completed.returncode
        if rc:
            transient = rc in opts.transient_exit_codes
            cls = FailureClass.TRANSIENT if transient else opts.nonzero_exit_class
            raise AdapterFailure(cls, f"command failed: {_exit_description(rc)}", tail)

    def _fail_reason(self, workdir: Path) -> str | None:
        """Why the code says it failed: its marker file, or a results file saying 'fail'."""
        marker = self.options.fail_marker
        if marker and (workdir / marker).is_file():
            text = (workdir / marker).read_text(errors="replace").strip()
            return text.splitlines()[0] if text else f"{marker} file present"
        results = workdir / self.options.output.source
        if self.options.output.file and results.is_file():
            with results.open(errors="replace") as f:
                head = f.read(64).lstrip()
            if head[:4].lower() == "fail":
                return f"{self.options.output.file} says {head.splitlines()[0]!r}"
        return None

    def _diagnostics(self, workdir: Path) -> dict[str, Any]:
        """Extra keys of a JSON results file (residual drift, cell count, ...)."""
        if self.options.output.format != "json":
            return {}
        try:
            data = parse_json((workdir / self.options.output.source).read_text(errors="replace"))
        except (OSError, ValueError):
            return {}
        return {k: v for k, v in data.items() if k not in Y_NAMES}

    def _read_output(self, workdir: Path) -> str:
        source = self.options.output.source
        try:
            return (workdir / source).read_text(errors="replace")
        except FileNotFoundError:
            message = f"{source} was not written"
        except OSError as exc:
            message = f"cannot read {source}: {exc}"
        raise AdapterFailure(FailureClass.INVALID_OUTPUT, message)

    def _log_tail(self, stdout: Path, stderr: Path) -> str:
        n = self.options.log_tail_lines
        parts = []
        for label, path in (("stdout", stdout), ("stderr", stderr)):
            lines = tail_lines(path, n)
            if lines:
                parts.append(f"--- {label} (last {len(lines)} lines) ---")
                parts += lines
        return "\n".join(parts)

    def close(self) -> None:
        """Nothing is held between jobs."""


def make_adapter(
    options: dict[str, Any], *, base_dir: Path | None = None, cores: int = 1
) -> CommandAdapter:
    """Entry point of the built-in ``command`` adapter (context: ``base_dir``, ``cores``)."""
    merged = dict(options) if base_dir is None else {"base_dir": base_dir, **options}
    return CommandAdapter(parse_options(CommandOptions, merged, NAME), cores=cores)
