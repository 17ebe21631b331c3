"""Sphinx configuration of the lcgym documentation site (``make docs``).

Pages are the Markdown files of this folder (MyST); tutorials are MyST-NB notebooks in
Markdown, executed at every build on small data the tutorial makes itself; the API reference
is generated from the docstrings of the public names of ``lcgym`` and ``lcgym_algos``.
"""

import os
from pathlib import Path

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
# Heading jumps (H3 to H5) come from the generated result pages (studies/critic_report.py).
# A link to a missing page or file is an error (no `myst.xref_missing` here): dataset cards are
# linked as their generated site pages, `cards/<name>.md`.
suppress_warnings = ["myst.header"]
nb_execution_mode = "force"
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_merge_streams = True
autodoc_member_order = "bysource"
autodoc_typehints = "description"
# defaults as written in the source (`style=DEFAULT_STYLE`), not their repr (a frozenset's order
# changes from run to run)
autodoc_preserve_defaults = True
autodoc_default_options = {"members": True, "imported-members": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False


CARDS = Path(__file__).parent / "cards"


def write_card_pages(app: object) -> None:
    """One site page per committed dataset card (``datasets/*.md``), included verbatim into
    ``docs/cards/`` (generated at every build, not committed): the list follows the files."""
    del app
    CARDS.mkdir(exist_ok=True)
    cards = sorted((Path(__file__).parent.parent / "datasets").glob("*.md"))
    for stale in set(CARDS.glob("*.md")) - {CARDS / c.name for c in cards}:
        stale.unlink()
    for card in cards:
        page = f"```{{include}} ../../datasets/{card.name}\n```\n"
        target = CARDS / card.name
        if not target.exists() or target.read_text() != page:  # unchanged pages stay cached
            target.write_text(page)


def setup(app: object) -> None:
    app.connect("builder-inited", write_card_pages)
