"""Sphinx configuration of the torchrl-coin docs (built with ``sphinx-build -W``)."""

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("RL_WARNINGS", "False")

import make_results  # noqa: E402  (regenerates the benchmark pages from the committed CSVs)

import torchrl_coin  # noqa: E402

make_results.main()

project = "torchrl-coin"
author = "torchrl-coin developers"
copyright = f"2026, {author}"
# the package's version (torchrl_coin/_version.py), the one place it is written
release = torchrl_coin.__version__
version = ".".join(release.split(".")[:2])
extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "sphinx.ext.mathjax",
    "sphinx.ext.intersphinx",
    "sphinx_gallery.gen_gallery",
]
autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "description"
# types go into the entries the docstring has (Args, Keyword Arguments), never a second list
autodoc_typehints_description_target = "documented"
autodoc_member_order = "bysource"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
templates_path = ["_templates"]
exclude_patterns = [
    "_build",
    "_templates",
    "tutorials_src",
    "tutorials/*.py",
    "tutorials/*.ipynb",
    "sg_execution_times.rst",
    "_generated/bench_*.rst",  # included by docs/benchmarks/<name>.rst, not pages of their own
]
html_theme = "furo"
html_static_path = []
html_title = f"{project} {release}"  # the version on every page

# The build is offline: each project's inventory is a small local file listing the objects
# these docs link to (docs/_inventories/make_inventories.py writes them); the links point
# at the projects' online docs.
_INV = Path(__file__).resolve().parent / "_inventories"
intersphinx_mapping = {
    "torch": ("https://docs.pytorch.org/docs/stable/", str(_INV / "torch.inv")),
    "tensordict": ("https://docs.pytorch.org/tensordict/stable/", str(_INV / "tensordict.inv")),
    "torchrl": ("https://docs.pytorch.org/rl/stable/", str(_INV / "torchrl.inv")),
    "gymnasium": ("https://gymnasium.farama.org/", str(_INV / "gymnasium.inv")),
}

sphinx_gallery_conf = {
    "examples_dirs": str(Path(__file__).parent / "tutorials_src"),
    "gallery_dirs": "tutorials",
    "filename_pattern": r"/tutorial_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "matplotlib_animations": False,
    # TorchRL's deprecation and future warnings are not the tutorials' subject: hidden
    # from the rendered pages (the tests still see them).
    "reset_modules": ("matplotlib", "seaborn", "gallery_setup.quiet_warnings"),
}

suppress_warnings = ["config.cache"]
