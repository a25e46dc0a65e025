"""A griffe extension: the docstrings' Sphinx roles as Markdown for the API reference.

The docstrings cite code with Sphinx roles (``:class:`~richpref.learning.Learner```,
``:func:`replay```), which Markdown would show literally. This rewrites each as inline code,
the last component only where the role asked for it (``~``), and leaves the rest as is.
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|obj|exc|const):`(~?)([^`]+)`")


def _markdown(match: re.Match) -> str:
    short, target = match.group(1), match.group(2).strip()
    if "<" in target and target.endswith(">"):  # :func:`text <target>`
        return f"`{target.split('<', 1)[0].strip()}`"
    return f"`{target.rsplit('.', 1)[-1] if short else target}`"


class SphinxRoles(griffe.Extension):
    """Rewrites every docstring's Sphinx roles as inline code (module docstring)."""

    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        """Rewrites ``obj``'s docstring, when it has one."""
        if obj.docstring is not None:
            obj.docstring.value = ROLE.sub(_markdown, obj.docstring.value)
