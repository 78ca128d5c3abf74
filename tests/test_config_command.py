"""``altraj config``: the defaults as TOML, the schema, and docs/config.md kept current."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

from altraj.orchestrator.cli import main
from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.config_doc import config_markdown, defaults_toml, toml_value, unit_of

DOCS = Path(__file__).resolve().parent.parent / "docs" / "config.md"


def test_defaults_toml_loads_back_to_the_defaults():
    text = defaults_toml()
    assert parse_config(tomllib.loads(text), "defaults") == StudyConfig()


def test_defaults_toml_names_every_field_with_its_unit():
    text = defaults_toml()
    data = StudyConfig().model_dump(mode="json")
    for section, fields in data.items():
        assert f"[{section}]" in text
        for name in fields:
            assert f"\n{name} = " in text or f"\n# {name} = " in text, name
    assert "altitude_m = 22000.0  # [m]" in text
    assert "budget = 250  # [-]; maximum exact calls" in text
    assert 'kernel = "matern52"  # one of matern52, matern32, rbf' in text


def test_toml_values_and_units():
    assert toml_value([1.0, 2]) == "[1.0, 2]" and toml_value(True) == "true"
    assert toml_value('a "b"') == '"a \\"b\\""'
    assert unit_of("reference_area_m2") == "m^2" and unit_of("t_final_s") == "s"
    assert unit_of("mach") == ""


def test_schema_is_json_with_every_section(capsys):
    assert main(["config", "--schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert set(StudyConfig.model_fields) <= set(schema["properties"])


def test_check_names_the_wrong_field(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[stop]\nbudget = -3\n")
    assert main(["config", "--check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "stop.budget" in err and len(err.strip().splitlines()) == 1


def test_docs_config_md_is_current():
    assert DOCS.read_text(encoding="utf-8") == config_markdown(), (
        "docs/config.md is stale: regenerate it with `altraj config --markdown > docs/config.md`"
    )


def test_defaults_file_gives_the_same_study_as_no_config(tmp_path):
    """Acceptance: altraj config --defaults > d.toml; altraj study --config d.toml gives
    the result of no config."""
    d = tmp_path / "d.toml"
    cmd = [sys.executable, "-m", "altraj.orchestrator.cli"]
    d.write_text(
        subprocess.run(
            [*cmd, "config", "--defaults"], capture_output=True, text=True, check=True
        ).stdout
    )
    results = []
    for extra in (["--config", str(d)], []):
        out = subprocess.run(
            [*cmd, "study", *extra, "--budget", "30", "--json", "--quiet"],
            capture_output=True,
            text=True,
            check=True,
            cwd=tmp_path,
        ).stdout
        summary = json.loads(out)
        summary.pop("wall_s")
        results.append(summary)
    assert results[0] == results[1] and results[0]["exact_calls"] == 30


def test_version(capsys):
    import altraj

    try:
        main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    assert capsys.readouterr().out.strip() == f"altraj {altraj.__version__}"
