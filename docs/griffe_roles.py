"""A griffe extension for the documentation build: the package's docstrings use Sphinx
roles (``:func:`jaxmotion.tune```); mkdocstrings renders Markdown. Each role becomes a
cross-reference where it names a public object (``jaxmotion.__all__``; a member such as
``TimedMotion.c1`` links to its class), else a code span."""

from __future__ import annotations

import re

import griffe

import jaxmotion

_ROLE = re.compile(r":(?:func|class|meth|attr|mod|data|obj|exc):`(~?)([^`]+)`")
_PUBLIC = set(jaxmotion.__all__)


def _target(name: str) -> str | None:
    """The public identifier a role's name refers to, or None."""
    head = name.removeprefix("jaxmotion.").split(".")[0]
    return "jaxmotion." + head if head in _PUBLIC else None


def _replace(match: re.Match) -> str:
    tilde, name = match.groups()
    shown = name.split(".")[-1] if tilde else name.removeprefix("jaxmotion.").removeprefix(".")
    target = _target(name)
    if target is None:
        return f"`{shown}`"
    return f"[`{shown}`][{target}]"


def convert(text: str) -> str:
    return _ROLE.sub(_replace, text)


class SphinxRoles(griffe.Extension):
    def on_object(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = convert(obj.docstring.value)
