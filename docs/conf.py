"""Sphinx configuration of the qpwash documentation site.

Build (from the repository root, with ``pip install -e ".[docs]"``)::

    sphinx-build -W --keep-going -b html docs docs/_build/html

Sphinx with numpydoc and the PyData theme; the Markdown pages (the user guide
and the design notes ``docs/*.md``) through MyST. Generated at build time,
never by hand: the CLI pages from :func:`qpwash.cli.build_parser`
(``_ext/qpwash_sphinx.py``), the backend table from the registry, the API
reference from the docstrings (``autosummary``, recursive over ``qpwash`` and
``qpwash.solvers``), and the results catalogue from the studies' manifests
(``experiments/catalogue.py``), written to ``_generated/``.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS / "_ext"))

import qpwash  # noqa: E402


def _write_catalogue() -> None:
    spec = importlib.util.spec_from_file_location("catalogue", ROOT / "experiments" / "catalogue.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["catalogue"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    out = DOCS / "_generated" / "results.md"
    out.parent.mkdir(exist_ok=True)
    text = module.site_page(module.load_studies())
    if not out.exists() or out.read_text(encoding="utf-8") != text:
        out.write_text(text, encoding="utf-8")


_write_catalogue()

project = "qpwash"
author = "qpwash developers"
copyright = "qpwash developers, BSD-3-Clause"
release = qpwash.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
    "qpwash_sphinx",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_ext", "_templates", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]

myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3

autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "none"  # numpydoc shows the documented types; the signatures keep the hints
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "pydata_sphinx_theme"
html_title = f"qpwash {release}"
html_static_path = ["_static"]
html_css_files = ["qpwash.css"]
html_theme_options = {
    "navbar_align": "left",
    "show_toc_level": 2,
    "navigation_depth": 3,
    "header_links_before_dropdown": 6,
    "secondary_sidebar_items": {"**": ["page-toc"], "index": []},
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_sidebars = {"index": []}
html_show_sourcelink = False
