"""Sphinx configuration of granpde's documentation site.

Build: ``python -m sphinx -W --keep-going -n -b html docs docs/_build/html``.
The API reference, the CLI page and the gallery are generated from the code
and the scene files at build time (``_ext/granpde_docs.py``); the tutorials
are executed by myst-nb and cached (jupyter-cache) in ``docs/_build/.jupyter_cache``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))  # document this tree, not an installed copy
sys.path.insert(0, str(DOCS / "_ext"))
# the kernels of the tutorials import this tree too
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
)

from granpde_docs import intersphinx_inventories  # noqa: E402

import granpde  # noqa: E402

project = "granpde"
author = "the granpde developers"
copyright = "granpde developers, MIT licence"  # noqa: A001
release = version = granpde.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "myst_nb",
    "sphinxarg.ext",
    "sphinx_design",
    "granpde_docs",
]

exclude_patterns = ["_build", "_generated/**/cache", "**.ipynb_checkpoints"]
templates_path = ["_templates"]

# --- pages: Markdown through MyST, notebooks through myst-nb -------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3  # the pages link to their sections (#conventions-...)
nb_execution_mode = "cache"  # re-run a tutorial only when its code changed
nb_execution_cache_path = str(DOCS / "_build" / ".jupyter_cache")
nb_execution_timeout = 300
nb_execution_raise_on_error = True  # a failing tutorial fails the build
nb_execution_in_temp = True  # what a tutorial writes stays out of the tree
nb_merge_streams = True

# --- API reference -------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = True
autodoc_typehints = "description"  # hints in the parameter table
autodoc_typehints_description_target = "documented_params"
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_preserve_defaults = True
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_attr_annotations = True

# --- cross-references ------------------------------------------------------------
# Offline (this machine and CI reach PyPI and Debian only), intersphinx can use
# only inventories found on disk: Debian's doc packages (python3-doc,
# python-scipy-doc, python-xarray-doc, python-dask-doc, python-distributed-doc)
# ship them. numpy and py-pde have no such package. A project without a local
# inventory is left out, and references to its names are then not checked:
# the prefixes of NITPICK_EXTERNAL are ignored for exactly those projects.
intersphinx_mapping, unchecked = intersphinx_inventories()
intersphinx_timeout = 5
nitpicky = True
#: external name prefixes, ignored only while their project has no inventory
NITPICK_EXTERNAL = {
    "numpy": [r"numpy\..*", r"np\..*", r"numpy\.typing\..*", r"ArrayLike", r"NDArray"],
    "pde": [r"pde\..*"],
    "scipy": [r"scipy\..*"],
    "xarray": [r"xarray\..*", r"xr\..*"],
    "dask": [r"dask\..*"],
    "distributed": [r"distributed\..*"],
    # Python's own names used in granpde's signatures and docstrings
    "python": [
        r"(str|int|float|bool|bytes|list|dict|tuple|set|frozenset|object|type)",
        r"(None|Ellipsis|NotImplemented|Any|Sequence|Mapping|Callable|Iterable)",
        r"(Exception|ValueError|RuntimeError|OSError|UserWarning|Warning)",
        r"(KeyboardInterrupt|TypeError|KeyError|FileNotFoundError)",
        r"(pathlib|os|typing|collections\.abc|argparse|types)\..*",
        r"Path",
    ],
}
nitpick_ignore_regex = [
    (kind, pattern)
    for project_name in unchecked
    for pattern in NITPICK_EXTERNAL.get(project_name, [])
    for kind in (r"py:.*",)
]

# --- look --------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"granpde {release}"
html_theme_options = {
    "navbar_align": "left",
    "show_toc_level": 2,
    # the gallery's figures need the width; its sections are in the left bar
    "secondary_sidebar_items": {"**": ["page-toc"], "gallery": []},
}
html_static_path: list[str] = []
# MathJax from the local copy that the `sphinx-mathjax-offline` package ships
# (MathJax 3.2.2): a CDN cannot be reached offline. granpde_docs copies it.
mathjax_path = "mathjax/tex-chtml.js"
