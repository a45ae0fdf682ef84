"""Sphinx configuration of microvib's documentation (python -m sphinx -W -j auto -b html docs docs/_build/html).

The validation pages' numbers and figures are made while the docs are built, by the scripts in
``docs/validation/`` (``_ext/generated.py`` runs them into ``docs/_generated/``), and the gallery's examples
are run by sphinx-gallery: nothing in the pages is typed by hand.
"""

import sys
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE / "_ext"))

import microvib  # noqa: E402

project = "microvib"
author = "The microvib developers"
copyright = "2026, The microvib developers"
release = microvib.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx_gallery.gen_gallery",
    "generated",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "_generated/*.md", "Thumbs.db", ".DS_Store", "examples/*",
                    "validation/*.py", "make_*.py", "loop_zoo.py", "open_loop_mismatch.py"]
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

autosummary_generate = True
autosummary_imported_members = False
# each object documented once, where it is defined (a package's re-exports are its modules' objects)
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False,
                           "ignore-module-all": True}
autodoc_member_order = "bysource"
# no table-of-contents entry per documented object: furo renders the whole site's navigation into every page,
# and Sphinx copies each page's table of contents, object entries and all, to build it (titles only) 220 times;
# each module page lists its objects in its own summary tables. Sphinx alone, gallery and validation scripts
# left out, 2 cores, 2026-12-23: 54.5 s with the entries, 37.9 s without.
toc_object_entries = False
autodoc_typehints = "none"
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_rtype = False
napoleon_use_ivar = True            # "Attributes" as fields: a dataclass's #: comments document them once
napoleon_use_param = False          # types as text: "ndarray (n, channels)" is a shape, not cross-references

sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "gallery",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "abort_on_example_error": True,
}

html_theme = "furo"
html_title = f"microvib {release}"
html_static_path = []
