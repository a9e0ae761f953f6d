"""The benchmark harness's own entry points (``python benchmarks/bridge.py``,
``table1.py``, ``dqn_suite.py``): right program names, help on every option, one-line
errors, fresh output folders; and the installed ``torchrl-coin`` command, which has no
harness sub-commands, never imports the harness and says how to run it instead."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_coin import cli

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = {"bridge": "bridge.py", "table1": "table1.py", "bench": "dqn_suite.py"}


def _harness_main(name: str):
    from coinbench import bridge_cli, suite_cli, table1

    return {"bridge": bridge_cli.main, "table1": table1.main, "bench": suite_cli.main}[name]


def _script(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    return subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=300,
    )


@pytest.mark.parametrize("script", sorted(SCRIPTS.values()))
def test_each_script_runs_from_any_folder_and_names_itself(script, tmp_path):
    done = _script(script, "--help", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: python benchmarks/{script} ")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_the_installed_command_has_no_harness_commands(name, capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    commands = capsys.readouterr().out
    assert "train" in commands and "plot" in commands
    assert name not in commands.split("options:")[0].split("positional arguments:")[-1]
    assert cli.main([name, "--quick"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"from a checkout of the repository: python benchmarks/{SCRIPTS[name]} --quick" in err


def test_the_cli_puts_nothing_on_sys_path(tmp_path, monkeypatch, capsys):
    (tmp_path / "benchmarks" / "coinbench").mkdir(parents=True)
    (tmp_path / "benchmarks" / "coinbench" / "__init__.py").write_text("")
    monkeypatch.chdir(tmp_path)
    before = list(sys.path)
    cli.main(["bench", "--help"])
    assert sys.path == before
    assert not hasattr(cli, "find_benchmarks")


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
    main = _harness_main("bridge")
    assert main(["--panels", "bogus"], prog="python benchmarks/bridge.py") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bogus" in err and "h15_det" in err
    assert err.startswith("python benchmarks/bridge.py")
    assert list(tmp_path.iterdir()) == []
    assert main(["--panels", "h15_det", "--workers", "0"]) == 2
    assert list(tmp_path.iterdir()) == []


def test_unwritable_out_is_one_line(capsys):
    assert _harness_main("table1")(["--out", "/proc/nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/proc/nope" in err


def test_bench_exit_codes(tmp_path, capsys):
    main = _harness_main("bench")
    assert main(["run", "--strategies", "nope", "--out", str(tmp_path)]) == 2
    assert "valid: egreedy" in capsys.readouterr().err
    assert main(["run", "--losses", "huber", "--out", str(tmp_path)]) == 2
    assert main(["run", "--seeds", "x"]) == 2
    assert main(["summary", "--out", str(tmp_path / "empty")]) == 2
    assert main([]) == 2
    assert not (tmp_path / "runs").exists()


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
