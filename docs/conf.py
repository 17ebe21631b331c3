"""Sphinx configuration of the lcgym documentation site (``make docs``).

Pages are the Markdown files of this folder (MyST); tutorials are MyST-NB notebooks in
Markdown, executed at every build on small data the tutorial makes itself; the API reference
is generated from the docstrings of the public names of ``lcgym`` and ``lcgym_algos``.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering in executed tutorials

project = "lcgym"
author = "the lcgym developers"
extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
]
source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = [
    "_build",
    "results/bench/**",
    "results/bench_v1/**",
    "results/cpu_v2/**",
    "results/lambda/**",
]
html_theme = "furo"
html_title = "lcgym"
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3
# Links to files outside the site (scripts, tests, the README) are kept as plain links.
# Heading jumps (H3 to H5) come from the generated result pages (bench/critic_report.py).
suppress_warnings = ["myst.xref_missing", "myst.header"]
nb_execution_mode = "force"
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_merge_streams = True
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "imported-members": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
