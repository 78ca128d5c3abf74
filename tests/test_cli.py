"""Command-line behaviour common to every sub-command."""

from __future__ import annotations

import argparse
import json
import logging

import pytest

from altraj.common.logs import JsonLineFormatter, add_logging_arguments, configure_logging
from altraj.orchestrator.cli import build_parser, main


def test_every_command_has_help(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name in sub.choices:
        with pytest.raises(SystemExit) as info:
            main([name, "--help"])
        assert info.value.code == 0
        assert "usage: altraj" in capsys.readouterr().out


def test_user_errors_are_one_line(capsys, tmp_path):
    assert main(["study", "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "altraj study: error: --resume needs --out FILE.h5, the study to continue"
    assert main(["run", "--workers", "0"]) == 2
    assert "--workers must be at least 1" in capsys.readouterr().err


def test_json_log_lines(capsys):
    parser = argparse.ArgumentParser()
    add_logging_arguments(parser)
    configure_logging(parser.parse_args(["--log-json", "-v"]))
    logging.getLogger("altraj.test").info("job %s done", "j1", extra={"job_id": "j1"})
    line = capsys.readouterr().err.strip().splitlines()[-1]
    record = json.loads(line)
    assert record["message"] == "job j1 done" and record["job_id"] == "j1"
    assert record["level"] == "info" and record["logger"] == "altraj.test"
    assert isinstance(JsonLineFormatter().format(logging.makeLogRecord({"msg": "x"})), str)


def test_an_existing_study_is_never_overwritten_without_force(tmp_path, capsys):
    out = tmp_path / "s.h5"
    out.write_bytes(b"days of CFD")
    assert main(["study", "--out", str(out), "--quiet"]) == 2
    assert "pass --resume to continue it, or --force" in capsys.readouterr().err
    assert out.read_bytes() == b"days of CFD"


def test_run_picks_a_fresh_default_store(tmp_path, monkeypatch):
    from altraj.orchestrator.commands.study import fresh_default

    monkeypatch.chdir(tmp_path)
    assert fresh_default("altraj-run").name == "altraj-run.h5"
    (tmp_path / "altraj-run.h5").write_bytes(b"")
    assert fresh_default("altraj-run").name == "altraj-run-2.h5"


def test_resume_refuses_a_change_of_strategy(tmp_path, capsys):
    out = tmp_path / "s.h5"
    assert main(["study", "--out", str(out), "--budget", "22", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["study", "--out", str(out), "--resume", "--strategy", "random"]) == 2
    assert "is a 'gp' study" in capsys.readouterr().err
