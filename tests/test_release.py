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


def test_changelog_has_an_unreleased_section_and_this_version_dated():
    text = (ROOT / "CHANGELOG.md").read_text()
    headings = re.findall(r"^## \[([^\]]+)\](.*)$", text, flags=re.MULTILINE)
    assert headings[0] == ("Unreleased", "")  # Keep a Changelog: the next release's notes first
    released = dict(headings[1:])
    assert re.fullmatch(r" - \d{4}-\d{2}-\d{2}", released[__version__]), released
    assert "keepachangelog.com/en/1.1.0" in text


def citation() -> dict:
    yaml = pytest.importorskip("yaml", reason="pyyaml is in the test extra")
    return yaml.safe_load((ROOT / "CITATION.cff").read_text())


def test_citation_file_cites_this_version_and_the_paper():
    cff = citation()
    required = {"cff-version", "message", "title", "authors"}  # CFF 1.2.0's required keys
    assert required <= set(cff), required - set(cff)
    assert cff["cff-version"] == "1.2.0"
    assert cff["type"] == "software"
    assert cff["version"] == __version__
    assert cff["license"] == pyproject()["project"]["license"] == "MIT"
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert f"## [{__version__}] - {cff['date-released']}" in changelog  # the same release date
    paper = cff["preferred-citation"]
    assert {"type", "title", "authors"} <= set(paper)
    assert all({"family-names", "given-names"} <= set(a) for a in paper["authors"])
    assert paper["url"] == pyproject()["project"]["urls"]["Paper"]


def test_readme_bibtex_is_the_citation_files_paper():
    paper = citation()["preferred-citation"]
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bibtex\n(.*?)```", readme, flags=re.DOTALL)
    assert len(blocks) == 1, "README.md: expected one bibtex block (the Citing section)"
    bib = blocks[0]
    assert f"title   = {{{paper['title']}}}" in bib
    names = " and ".join(f"{a['family-names']}, {a['given-names']}" for a in paper["authors"])
    assert f"author  = {{{names}}}" in bib
    assert f"doi     = {{{paper['doi']}}}" in bib
    assert f"year    = {{{paper['year']}}}" in bib
