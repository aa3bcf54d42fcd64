"""A tiny document model for the validation report, written as Markdown or as one HTML page.

A document is a sequence of blocks: :class:`Heading`, :class:`Paragraph`, :class:`Table`
and :class:`Image`. Text supports two inline marks, ``**bold**`` and ```code```; every
other character is literal, so both writers escape what their format would interpret
(Markdown: ``\\ * _ [ ] < > &`` and, in table cells, ``|``; HTML: everything).
"""

from __future__ import annotations

import html
import re
from collections.abc import Iterable
from dataclasses import dataclass

__all__ = ["Block", "Heading", "Image", "Paragraph", "Table", "to_html", "to_markdown"]


@dataclass(frozen=True)
class Heading:
    """A section heading, ``level`` 1 (title) to 6."""

    text: str
    level: int = 2

    def __post_init__(self) -> None:
        if not 1 <= self.level <= 6:
            raise ValueError(f"Heading level {self.level}: 1 to 6")


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of text with ``**bold**`` and ```code``` inline marks."""

    text: str


@dataclass(frozen=True)
class Table:
    """A table: a header row and rows of the same length (cells as text, inline marks)."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "header", tuple(str(c) for c in self.header))
        object.__setattr__(self, "rows", tuple(tuple(str(c) for c in r) for r in self.rows))
        if not self.header:
            raise ValueError("Table: empty header")
        bad = [i for i, r in enumerate(self.rows) if len(r) != len(self.header)]
        if bad:
            raise ValueError(f"Table rows {bad}: not {len(self.header)} cells")


@dataclass(frozen=True)
class Image:
    """An image, ``path`` relative to the report, with an optional caption."""

    path: str
    caption: str = ""


Block = Heading | Paragraph | Table | Image

# a code span, or a bold run that may hold code spans (so ``**a `**` b**`` stays whole)
_INLINE = re.compile(r"`([^`]+)`|\*\*((?:`[^`]*`|[^`])+?)\*\*")
_MD_SPECIAL = re.compile(r"([\\*_\[\]`])")
_MD_LINE_START = re.compile(r"^(\s*)([#>+=-]|\d+[.)])", re.MULTILINE)


def _tokens(text: str) -> list[tuple[str, object]]:
    """Split text into ("text", str), ("code", str) and ("bold", tokens)."""
    out: list[tuple[str, object]] = []
    pos = 0
    for m in _INLINE.finditer(text):
        if m.start() > pos:
            out.append(("text", text[pos:m.start()]))
        if m.group(1) is not None:
            out.append(("code", m.group(1)))
        else:
            out.append(("bold", _tokens(m.group(2))))
        pos = m.end()
    if pos < len(text):
        out.append(("text", text[pos:]))
    return out


# ------------------------------------------------------------------------------ Markdown

def _md_text(s: str, cell: bool) -> str:
    s = _MD_SPECIAL.sub(r"\\\1", s)
    s = s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    if cell:
        s = s.replace("|", "\\|").replace("\n", " ")
    return s


def _md_code(s: str, cell: bool) -> str:
    fence = "``" if "`" in s else "`"
    pad = " " if s.startswith("`") or s.endswith("`") else ""
    if cell:
        s = s.replace("|", "\\|").replace("\n", " ")
    return f"{fence}{pad}{s}{pad}{fence}"


def _md_inline(text: str, *, cell: bool = False) -> str:
    def render(tokens) -> str:
        parts = []
        for kind, value in tokens:
            if kind == "text":
                parts.append(_md_text(value, cell))
            elif kind == "code":
                parts.append(_md_code(value, cell))
            else:
                parts.append(f"**{render(value)}**")
        return "".join(parts)

    out = render(_tokens(text))
    # a line that starts like a heading, quote, list or setext rule stays a paragraph line
    return out if cell else _MD_LINE_START.sub(lambda m: f"{m[1]}\\{m[2]}", out)


def _md_url(path: str) -> str:
    if re.search(r"[\s()<>]", path):
        return "<" + path.replace("<", "%3C").replace(">", "%3E") + ">"
    return path


def _md_block(block: Block) -> str:
    if isinstance(block, Heading):
        return "#" * block.level + " " + _md_inline(block.text, cell=True).replace("\\|", "|")
    if isinstance(block, Paragraph):
        return _md_inline(block.text)
    if isinstance(block, Table):
        lines = []
        if block.caption:
            lines += [_md_inline(block.caption), ""]
        lines.append("| " + " | ".join(_md_inline(c, cell=True) for c in block.header) + " |")
        lines.append("|" + "|".join(" --- " for _ in block.header) + "|")
        lines += ["| " + " | ".join(_md_inline(c, cell=True) for c in row) + " |"
                  for row in block.rows]
        return "\n".join(lines)
    if isinstance(block, Image):
        alt = _md_inline(block.caption, cell=True).replace("\\|", "|")
        out = f"![{alt}]({_md_url(block.path)})"
        return out + ("\n\n" + _md_inline(block.caption) if block.caption else "")
    raise TypeError(f"not a report block: {block!r}")


def to_markdown(blocks: Iterable[Block]) -> str:
    """The document as GitHub-flavoured Markdown, blocks separated by blank lines.

    Parameters
    ----------
    blocks : iterable of Heading, Paragraph, Table, Image

    Returns
    -------
    str
        Markdown text ending in one newline; tables as GFM pipe tables (``|`` in a cell
        escaped), images as ``![caption](path)`` followed by the caption.

    Raises
    ------
    TypeError
        For an object that is not a block.
    """
    return "\n\n".join(_md_block(b) for b in blocks) + "\n"


# ---------------------------------------------------------------------------------- HTML

_CSS = """
body { font-family: system-ui, sans-serif; line-height: 1.45; color: #222;
       max-width: 60rem; margin: 2rem auto; padding: 0 1rem; }
h1, h2, h3, h4, h5, h6 { line-height: 1.2; margin-top: 1.6em; }
code { font-family: ui-monospace, monospace; background: #f2f2f2; padding: 0 0.2em; }
table { border-collapse: collapse; margin: 1em 0; }
caption { caption-side: top; text-align: left; font-style: italic; padding-bottom: 0.3em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; }
th { background: #eee; }
tbody tr:nth-child(even) { background: #fafafa; }
figure { margin: 1.5em 0; }
figure img { max-width: 100%; height: auto; }
figcaption { font-style: italic; color: #444; }
""".strip()


def _html_inline(text: str) -> str:
    def render(tokens) -> str:
        parts = []
        for kind, value in tokens:
            if kind == "text":
                parts.append(html.escape(value))
            elif kind == "code":
                parts.append(f"<code>{html.escape(value)}</code>")
            else:
                parts.append(f"<strong>{render(value)}</strong>")
        return "".join(parts)

    return render(_tokens(text))


def _html_block(block: Block) -> str:
    if isinstance(block, Heading):
        return f"<h{block.level}>{_html_inline(block.text)}</h{block.level}>"
    if isinstance(block, Paragraph):
        return f"<p>{_html_inline(block.text)}</p>"
    if isinstance(block, Table):
        lines = ["<table>"]
        if block.caption:
            lines.append(f"<caption>{_html_inline(block.caption)}</caption>")
        lines.append("<thead><tr>" + "".join(f"<th>{_html_inline(c)}</th>"
                                             for c in block.header) + "</tr></thead>")
        lines.append("<tbody>")
        lines += ["<tr>" + "".join(f"<td>{_html_inline(c)}</td>" for c in row) + "</tr>"
                  for row in block.rows]
        lines.append("</tbody>")
        lines.append("</table>")
        return "\n".join(lines)
    if isinstance(block, Image):
        src = html.escape(block.path, quote=True)
        alt = html.escape(block.caption, quote=True)
        cap = f"\n<figcaption>{_html_inline(block.caption)}</figcaption>" if block.caption else ""
        return f'<figure>\n<img src="{src}" alt="{alt}">{cap}\n</figure>'
    raise TypeError(f"not a report block: {block!r}")


def to_html(blocks: Iterable[Block], title: str) -> str:
    """The document as one self-contained HTML page (inline CSS, no scripts).

    Parameters
    ----------
    blocks : iterable of Heading, Paragraph, Table, Image
    title : str
        The page's ``<title>`` (the body holds only the blocks, as the Markdown does).

    Returns
    -------
    str
        An HTML5 page; all text escaped, tables with a ``<thead>`` header row, images as
        ``<figure>`` with a ``<figcaption>``.

    Raises
    ------
    TypeError
        For an object that is not a block.
    """
    body = "\n".join(_html_block(b) for b in blocks)
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>\n{_CSS}\n</style>\n</head>\n"
            f"<body>\n<main>\n{body}\n</main>\n</body>\n</html>\n")
