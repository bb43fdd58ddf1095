"""Griffe extension of the API pages: the docstrings' reStructuredText markup, readable as Markdown.

The package's docstrings use Sphinx roles (``:class:`~.protocol.Policy```) and literal
blocks introduced by ``::``. MkDocs renders docstrings as Markdown, where a role would
show as ``:class:`` followed by the name. This extension rewrites each docstring before
it is rendered:

* ``:role:`target``` becomes the code span ```target```; ``~a.b.C`` shows ``C`` (Sphinx's
  short form) and ``title <target>`` shows ``title``;
* a paragraph ending in ``::`` (a literal block follows) ends in ``:``.

Nothing else changes; indented blocks are Markdown code blocks already.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

ROLE = re.compile(
    r":(?:py:)?(?:class|func|meth|mod|data|attr|obj|exc|math|const|ref|doc):`([^`]+)`"
)
TITLED = re.compile(r"^(.*?)\s*<([^>]+)>$")


def _role(match: re.Match) -> str:
    target = match.group(1).strip()
    titled = TITLED.match(target)
    if titled:
        return f"`{titled.group(1)}`"
    if target.startswith("~"):
        target = target[1:].split(".")[-1]
    return f"`{target}`"


def rewrite(text: str) -> str:
    """The docstring ``text`` with roles as code spans and ``::`` paragraph ends as ``:``."""
    text = ROLE.sub(_role, text)
    text = re.sub(r"^[ \t]*\.\. code-block::.*\n", "", text, flags=re.M)
    return re.sub(r"(\S)::$", r"\1:", text, flags=re.M)


class RstRoles(griffe.Extension):
    """Rewrites every object's docstring once the object tree is loaded."""

    def on_object(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = rewrite(obj.docstring.value)
