"""A griffe extension for the API reference: sdsef's reST-flavoured docstrings, read as Markdown.

mkdocstrings renders a docstring as Markdown. sdsef's docstrings are prose written for
``help()`` and Sphinx-like readers, so before rendering this extension rewrites, outside code:

* ``:func:`x```, ``:mod:`~a.b```, ... (any role) into a cross-reference that links where the
  target is in the reference and stays plain code where it is not (no warning either way);
* ``>>>`` sessions into code blocks, and a paragraph's closing ``::`` into ``:``;
* a section title underlined with ``---`` or ``===`` into a bold line;
* the ``*`` of math such as ``x*`` or ``ψ(x*_n)`` and tags such as ``<name>`` into literal text,
  so that Markdown reads neither as emphasis nor as HTML.

Nothing in ``src/`` changes; ``mkdocs.yml`` loads this file by path (``extensions:``).
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?[a-z]+:`(~?)([^`<>]+?)`")
_CODE = re.compile(r"``.+?``|`[^`\n]+`|<autoref [^>]*>.*?</autoref>")
_EMPHASIS = re.compile(r"(?<![\w*\\])(\*\*?)(?![\s*])[^*\n]+?(?<![\s*\\])\1(?![\w*])")
_STAR = re.compile(r"(?<!\\)\*")
_TAG = re.compile(r"<(?=[A-Za-z_/])")
_UNDERLINE = re.compile(r"^\s*([-=~^])\1{2,}\s*$")


def _target(obj: griffe.Object, name: str) -> str:
    """The dotted path a role's target most likely names, seen from the object that holds the docstring."""
    collection = obj.modules_collection
    scopes = [obj, *_parents(obj)]
    candidates = [name] if name.startswith("sdsef") else [f"{scope.path}.{name}" for scope in scopes] + [name]
    for candidate in candidates:
        try:
            found = collection[candidate]
        except (KeyError, ValueError, griffe.AliasResolutionError):
            continue
        try:
            return found.final_target.path if found.is_alias else found.path
        except (griffe.AliasResolutionError, griffe.CyclicAliasError):
            return candidate
    return candidates[0]


def _parents(obj: griffe.Object) -> list[griffe.Object]:
    out = []
    parent = obj.parent
    while parent is not None:
        out.append(parent)
        parent = parent.parent
    return out


def _roles(text: str, obj: griffe.Object) -> str:
    def link(match: re.Match[str]) -> str:
        short, name = match[1] == "~", match[2].strip().removesuffix("()")
        shown = name.rsplit(".", 1)[-1] if short else name
        return f'<autoref identifier="{_target(obj, name)}" optional><code>{shown}</code></autoref>'

    return _ROLE.sub(link, text)


def _inline(line: str) -> str:
    """Escape math stars and tag-like ``<`` outside code spans and outside real emphasis."""
    out, last = [], 0
    for match in _CODE.finditer(line):
        out.append(_prose(line[last : match.start()]))
        out.append(match[0])
        last = match.end()
    out.append(_prose(line[last:]))
    return "".join(out)


def _prose(text: str) -> str:
    out, last = [], 0
    for match in _EMPHASIS.finditer(text):
        out.append(_escape(text[last : match.start()]))
        out.append(match[0])
        last = match.end()
    out.append(_escape(text[last:]))
    return "".join(out)


def _escape(text: str) -> str:
    return _TAG.sub("&lt;", _STAR.sub(r"\\*", text))


def markdown(text: str, obj: griffe.Object) -> str:
    """The docstring ``text`` of ``obj`` rewritten as Markdown (see the module docstring)."""
    lines = _roles(text, obj).split("\n")
    out: list[str] = []
    in_doctest = in_literal = in_code = False
    literal_indent = doctest_indent = 0
    for i, line in enumerate(lines):
        stripped = line.strip()
        indent = len(line) - len(line.lstrip())
        if in_doctest and not stripped:
            out += ["```", ""]
            in_doctest = False
            continue
        if in_doctest:
            out.append(line[min(indent, doctest_indent) :])
            continue
        if stripped.startswith(">>>"):
            out += ["", "```pycon", stripped]
            in_doctest, doctest_indent = True, indent
            continue
        if in_literal and stripped and indent <= literal_indent:
            in_literal = False
        # An indented block after a blank line is code in Markdown: left as it is.
        in_code = bool(stripped) and indent >= 4 and (in_code or not out or not out[-1].strip())
        if in_literal or in_code or not stripped:
            in_code = in_code or (not stripped and (in_literal or bool(out and out[-1].startswith("    "))))
            out.append(line)
            continue
        if stripped.endswith("::"):
            line = line[:-2].rstrip() + (":" if line[:-2].strip() else "")
            in_literal, literal_indent = True, indent
        following = lines[i + 1] if i + 1 < len(lines) else ""
        if stripped and _UNDERLINE.match(following) and not _UNDERLINE.match(line):
            out.append(f"**{_inline(stripped)}**")
            continue
        if _UNDERLINE.match(line) and out and out[-1].startswith("**"):
            out.append("")
            continue
        out.append(_inline(line))
    if in_doctest:
        out.append("```")
    return "\n".join(out)


class RestDocstrings(griffe.Extension):
    """Rewrites every docstring of a loaded package once it is complete."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        for obj in _walk(pkg):
            if obj.docstring is not None:
                obj.docstring.value = markdown(obj.docstring.value, obj)


def _walk(obj: griffe.Object) -> list[griffe.Object]:
    found = [obj]
    for member in obj.members.values():
        if not member.is_alias and isinstance(member, griffe.Object):
            found += _walk(member)
    return found
