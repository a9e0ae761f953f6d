"""The harness sub-commands of ``torchrl-coin`` (bridge, table1, bench): run from a checkout,
right program names, help on every option, one-line errors, fresh output folders; and the
installed package never importing the harness."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_coin import cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["bridge", "table1", "bench"])
def test_help_names_the_command(name, capsys):
    assert cli.main([name, "--help"]) == 0
    assert capsys.readouterr().out.startswith(f"usage: torchrl-coin {name} ")


def test_every_option_has_help():
    from coinbench import bridge_cli, suite_cli, table1

    parsers = [bridge_cli.build_parser(), table1.build_parser()]
    suite = suite_cli.build_parser()
    parsers += list(next(a for a in suite._actions if a.dest == "cmd").choices.values())
    for parser in parsers:
        for action in parser._actions:
            assert action.help, f"{parser.prog}: {action.option_strings or action.dest} has no help"


def test_bad_panels_is_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    # outside the checkout, as an installed (not editable) package finds no harness there
    monkeypatch.setattr(cli, "find_benchmarks", lambda start=None: ROOT / "benchmarks")
    assert cli.main(["bridge", "--panels", "bogus"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bogus" in err and "h15_det" in err
    assert list(tmp_path.iterdir()) == []
    assert cli.main(["bridge", "--panels", "h15_det", "--workers", "0"]) == 2
    assert list(tmp_path.iterdir()) == []


def test_unwritable_out_is_one_line(capsys):
    assert cli.main(["table1", "--out", "/proc/nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/proc/nope" in err


def test_bench_exit_codes(tmp_path, capsys):
    assert cli.main(["bench", "run", "--strategies", "nope", "--out", str(tmp_path)]) == 2
    assert "valid: egreedy" in capsys.readouterr().err
    assert cli.main(["bench", "run", "--losses", "huber", "--out", str(tmp_path)]) == 2
    assert cli.main(["bench", "run", "--seeds", "x"]) == 2
    assert cli.main(["bench", "summary", "--out", str(tmp_path / "empty")]) == 2
    assert cli.main(["bench"]) == 2
    assert not (tmp_path / "runs").exists()


def test_without_a_checkout_it_says_how_to_run_the_script(monkeypatch, capsys):
    monkeypatch.setattr(cli, "find_benchmarks", lambda start=None: None)
    assert cli.main(["bridge", "--quick"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "run it from a checkout of the repository: python benchmarks/bridge.py --quick" in err


def test_find_benchmarks_from_inside_the_checkout(tmp_path):
    assert cli.find_benchmarks(ROOT / "tests") == ROOT / "benchmarks"
    assert cli.find_benchmarks(ROOT / "benchmarks" / "results") == ROOT / "benchmarks"


def test_fresh_output_folders(tmp_path, monkeypatch):
    from coinbench.paths import fresh_out

    monkeypatch.chdir(tmp_path)
    first = fresh_out("bridge")
    assert first.parent == Path("runs") / "bench" and first.name.startswith("bridge-")
    first.mkdir(parents=True)
    second = fresh_out("bridge")
    assert second != first and not second.exists()


@pytest.mark.slow
def test_the_package_never_imports_the_harness():
    code = (
        "import pkgutil, sys, importlib, torchrl_coin\n"
        "for m in pkgutil.walk_packages(torchrl_coin.__path__, 'torchrl_coin.'):\n"
        "    importlib.import_module(m.name)\n"
        "print(sorted(n for n in sys.modules if n.split('.')[0] == 'coinbench'))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    ).stdout
    assert out.strip() == "[]"
    assert not list((ROOT / "torchrl_coin").glob("bench/*.py"))
    assert not (ROOT / "torchrl_coin" / "analysis.py").exists()
