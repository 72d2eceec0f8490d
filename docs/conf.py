"""Sphinx configuration of the rodopt documentation.

Build (from the repository root):

    pip install '.[docs]' && sphinx-build -W --keep-going -b html docs docs/_build/html

The gallery (docs/examples/plot_*.py) is executed by sphinx-gallery on every build and
written to docs/auto_examples/; the API pages are autodoc + numpydoc.
"""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OMP_NUM_THREADS", "1")

# The package documented is the installed one (`pip install '.[docs]'` installs it).
import rodopt  # noqa: E402

project = "rodopt"
author = "the rodopt developers"
copyright = "the rodopt developers, MIT licence"
release = rodopt.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext"}
root_doc = "index"
# examples/ holds the gallery's sources (sphinx-gallery turns them into auto_examples/);
# paper.md is written by benchmarks/paper.py and offered as a download, not parsed.
exclude_patterns = ["_build", "examples", "gen_modules", "**.ipynb_checkpoints"]

# ---- autodoc / numpydoc ------------------------------------------------------
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"          # numpydoc sections carry the types
numpydoc_show_class_members = False  # no autosummary stubs for class members
numpydoc_class_members_toctree = False
numpydoc_validation_checks = set()

# No intersphinx: CI reaches no documentation hosts, and -W would turn a failed
# inventory download into an error.

# ---- sphinx-gallery ------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",      # run every plot_*.py
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "download_all_examples": False,
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "reset_modules": ("matplotlib",),
    "show_memory": False,
    "min_reported_time": 0,
}

# ---- HTML ------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"rodopt {release}"
html_theme_options = {
    "navigation_depth": 3,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_static_path = []
html_show_sourcelink = False
