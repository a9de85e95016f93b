"""The `gcs` command line as a whole: --version, one metavar style in every --help, and options
checked before any long work starts."""

from __future__ import annotations

import argparse
import importlib.metadata
import re
import time
import tomllib
from pathlib import Path

import pytest

from gcs import cli
from gcs.cli import build_parser, main
from mission.export import ALL_FORMATS

#: UPPERCASE nouns, one word: DIR, FILE, URL, LIST, N (a count), S (seconds), M (metres).
METAVAR = re.compile(r"[A-Z][A-Z0-9_]*")

REPO = Path(__file__).resolve().parents[2]


def subcommands() -> dict[str, argparse.ArgumentParser]:
    [sub] = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_version_names_the_installed_distribution(capsys: pytest.CaptureFixture[str]) -> None:
    expected = f"gcs {importlib.metadata.version('wsn-mission')}\n"
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == expected
    with pytest.raises(SystemExit) as exc:  # the parser's own --version (listed by --help) agrees
        build_parser("plan").parse_args(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out == expected


def test_version_without_installed_metadata_is_pyproject_s(monkeypatch: pytest.MonkeyPatch) -> None:
    def not_installed(name: str) -> str:
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", not_installed)
    with open(REPO / "pyproject.toml", "rb") as fh:
        assert cli.package_version() == tomllib.load(fh)["project"]["version"]


@pytest.mark.parametrize("command", cli.COMMANDS)
def test_every_value_has_an_uppercase_metavar(command: str) -> None:
    parser = subcommands()[command]
    bad = []
    for action in parser._actions:
        if action.nargs == 0:  # flags: --quiet, --help, --strict ...
            continue
        metavar = action.metavar if action.metavar is not None else (action.dest if not action.option_strings else None)
        if not (isinstance(metavar, str) and METAVAR.fullmatch(metavar)):
            bad.append(f"{'/'.join(action.option_strings) or action.dest}: {metavar!r}")
    assert not bad, f"gcs {command}: " + ", ".join(bad)


def test_reproduce_quick_help_gives_one_measured_figure(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps the help text
    assert "--quick fewer Monte Carlo trials and grid points, and no check that needs minutes (the report lists them; about 30 s on 2 cores)" in text
    assert text.count(" s on 2 cores") == 1  # one figure, not one per place it was measured


@pytest.fixture()
def no_optimiser(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: object, **__: object) -> None:
        raise AssertionError("the optimiser ran before the options were checked")

    monkeypatch.setattr("mission.planner.make_plan", refuse)


def test_plan_refuses_an_unknown_format_before_optimising(tmp_path: Path, capsys: pytest.CaptureFixture[str], no_optimiser: None) -> None:
    out = tmp_path / "out"
    t0 = time.perf_counter()
    assert main(["plan", "--formats", "waypoints,kml", "-o", str(out)]) == 2
    assert time.perf_counter() - t0 < 1.0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("gcs plan: error: --formats waypoints,kml: unknown export format 'kml'")
    assert f"choose from {', '.join(ALL_FORMATS)}" in err and "Traceback" not in err
    assert not out.exists()


def test_plan_refuses_an_output_it_cannot_write_before_optimising(tmp_path: Path, capsys: pytest.CaptureFixture[str], no_optimiser: None) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    t0 = time.perf_counter()
    assert main(["plan", "-o", str(blocker / "out")]) == 2
    assert time.perf_counter() - t0 < 1.0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"gcs plan: error: -o {blocker / 'out'}: {blocker} is a file, not a folder")
    assert main(["plan", "-o", str(tmp_path / "x"), "--preset", "papr"]) == 2
    err = capsys.readouterr().err
    assert "--preset" in err and "invalid choice: 'papr'" in err and "'paper'" in err
    assert not (tmp_path / "x").exists()
