"""Sphinx configuration of the sb3_hpg documentation (``pip install -e ".[docs]"``, then
``sphinx-build -W -b html docs docs/_build/html``)."""

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS / "_ext"))
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "envs"))
os.environ.setdefault("MUJOCO_GL", "egl")

import sb3_hpg  # noqa: E402

project = "sb3_hpg"
author = "sb3_hpg contributors"
copyright = "2024, sb3_hpg contributors"
version = release = sb3_hpg.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx_rtd_theme",
    "hpg_docs",
]

templates_path: list[str] = []
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
master_doc = "index"
language = "en"
pygments_style = "sphinx"

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_class_signature = "separated"
autodoc_default_options = {"show-inheritance": True}

html_theme = "sphinx_rtd_theme"
html_theme_options = {"navigation_depth": 3, "collapse_navigation": False}
html_static_path: list[str] = ["_static"]
html_css_files: list[str] = ["hpg.css"]  # the option tables wrap their text (the theme keeps cells on one line)
html_title = f"sb3_hpg {release}"

# The docstrings write the action dimension as |A| and |A_bar|: render those as text, not as substitutions.
rst_prolog = """
.. |A| unicode:: U+007C U+0041 U+007C
.. |A_bar| unicode:: U+007C U+0041 U+0305 U+007C
"""

# the cost figures quoted by the pages, computed from benchmarks/results (one source: docs/_ext/figures.py)
from figures import rst_substitutions  # noqa: E402

rst_epilog = rst_substitutions()
