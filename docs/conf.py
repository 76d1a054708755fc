"""Sphinx configuration of the carfollow docs (MyST markdown, the furo theme).

Build: ``python -m sphinx -W --keep-going -b html docs docs/_build/html``. The configuration
reference and the page of each env id (with its rendered episode) are generated from the
installed package when the docs are built (``_ext/carfollow_docs.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent / "_ext"))

import carfollow  # noqa: E402

project = "carfollow"
author = "the carfollow developers"
copyright = "2026, the carfollow developers"
release = carfollow.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "carfollow_docs",
]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "_ext", "Thumbs.db", ".DS_Store"]
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
# Headings as link targets, GitHub's way (`page.md#a-heading`).
myst_heading_anchors = 3
html_theme = "furo"
html_title = f"carfollow {release}"
html_static_path: list[str] = []
autodoc_member_order = "bysource"
autodoc_typehints = "description"
# Gymnasium's own docstrings (reset, step, ...) are written for its docs, not these.
autodoc_inherit_docstrings = False
autodoc_default_options = {"members": True, "show-inheritance": True}
# The optional extras' packages (training, Ray, platoons of agents, traffic sources) are mocked,
# so that `pip install ".[docs]"` builds the whole API without them; the tests build the site
# with them blocked.
OPTIONAL_PACKAGES = ["stable_baselines3", "ray", "rliable", "pettingzoo", "highway_env", "libsumo", "sumo", "torch"]
autodoc_mock_imports = OPTIONAL_PACKAGES
