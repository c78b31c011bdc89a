"""Sphinx configuration: Markdown pages through MyST, math by $...$ and $$...$$.

Build with `make docs` (warnings are errors); the key reference keys.md is written by
gen_keys.py, not by the build.
"""

project = "sphere-triax"
author = "sphere-triax developers"
copyright = "sphere-triax developers"

extensions = ["myst_parser"]
myst_enable_extensions = ["dollarmath"]
# anchors for headings down to ###, so that pages can link to a section
myst_heading_anchors = 3

source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

html_theme = "alabaster"
html_title = "sphere-triax"
