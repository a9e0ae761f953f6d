"""What a release promises: one version, shown by the package, the command line and its
metadata."""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import pytest

import torchrl_coin
from torchrl_coin import cli
from torchrl_coin._version import __version__

ROOT = Path(__file__).resolve().parents[1]


def pyproject() -> dict:
    tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from 3.11")
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_version_is_a_release_number():
    assert re.fullmatch(r"\d+\.\d+\.\d+", __version__), __version__
    assert torchrl_coin.__version__ == __version__


def test_cli_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out == f"torchrl-coin {__version__}\n"


def test_pyproject_reads_the_version_from_the_package():
    project = pyproject()
    assert "version" not in project["project"]  # no second literal to forget
    assert "version" in project["project"]["dynamic"]
    attr = project["tool"]["setuptools"]["dynamic"]["version"]["attr"]
    assert attr == "torchrl_coin._version.__version__"
    assert project["project"]["scripts"]["torchrl-coin"] == "torchrl_coin.cli:main"


def test_installed_metadata_has_the_package_version():
    try:
        installed = importlib.metadata.version("torchrl-coin")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("torchrl-coin is not installed (only on the path)")
    assert installed == __version__
