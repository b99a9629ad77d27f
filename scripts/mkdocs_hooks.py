"""The docs build's own code, named in mkdocs.yml: the study reports of
results/ on the site (mkdocs hooks), and the docstrings' Sphinx roles as
code (a griffe extension, for mkdocstrings' API pages).

The pages under docs/ link the reports as ``../results/NAME``, which is right
on GitHub and in a checkout but outside mkdocs' docs_dir, so ``mkdocs build
--strict`` would refuse every such link.  :func:`on_files` adds the files at
the top of results/ to the site as ``results/NAME`` and :func:`on_page_markdown`
points the pages' links there; the pages themselves stay as they are.

The docstrings write ``:class:`~tissue_env.sim.Tissue``` and the like
(Sphinx roles), which Markdown would show with the role's name in front:
:class:`SphinxRoles` turns each into a code span (``Tissue``; the full path
without the ``~``).
"""
from __future__ import annotations

import re
from pathlib import Path

import griffe

RESULTS = "results"
ROLE = re.compile(r":(?:py:)?(?:class|meth|func|attr|mod|data|obj|exc|const):`(~?)([^`]+)`")


def plain_roles(text):
    """``:meth:`~a.B.c``` -> ```c```, ``:class:`a.B``` -> ```a.B```."""
    return ROLE.sub(lambda m: "`" + (m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2)) + "`", text)


class SphinxRoles(griffe.Extension):
    def on_instance(self, *, obj, **kwargs):
        if obj.docstring is not None:
            obj.docstring.value = plain_roles(obj.docstring.value)


def on_files(files, config):
    from mkdocs.structure.files import File

    folder = Path(config.config_file_path).parent / RESULTS
    for p in sorted(folder.iterdir()):
        if p.is_file() and not p.name.startswith("."):
            files.append(File.generated(config, f"{RESULTS}/{p.name}", abs_src_path=str(p)))
    return files


def on_page_markdown(markdown, page, config, files):
    uri = page.file.src_uri
    if uri.startswith(RESULTS + "/"):
        return markdown
    # a page d folders deep under docs/ reaches results/ through d + 1 "../" in the checkout, d on the site
    up = "../" * uri.count("/")
    return markdown.replace(f"]({up}../{RESULTS}/", f"]({up}{RESULTS}/")
