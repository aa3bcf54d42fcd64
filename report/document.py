"""The report's document model, written as Markdown and as one self-contained HTML page.

A document is a sequence of blocks: :class:`Heading`, :class:`Paragraph`, :class:`Table`
and :class:`Image`. Their text is CommonMark inline Markdown (``**bold**``, ```code```;
wrap text that comes from outside, a scene's name or an exception, in :func:`literal`).
The Markdown file is that text as it is, tables as GFM pipe tables; the HTML page is the
same Markdown rendered by markdown-it-py (raw HTML off, so nothing gets through
unescaped) inside a Jinja2 page, every figure embedded as a ``data:`` URI in a
``<figure>`` with its alt text and ``<figcaption>``, so the page travels alone.
"""

from __future__ import annotations

import base64
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from jinja2 import Environment
from markdown_it import MarkdownIt
from markupsafe import Markup

__all__ = ["Block", "Heading", "Image", "Paragraph", "Table", "literal", "to_html",
           "to_markdown"]

#: CommonMark with GFM tables; raw HTML is shown as text, not passed through.
_MD = MarkdownIt("commonmark", {"html": False}).enable("table")
#: A figure's file: a plain name beside the report (no directories, no URL escaping).
_FIGURE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*\.png")
#: CommonMark lets a backslash escape any ASCII punctuation character (spec 2.4).
_ASCII_PUNCTUATION = re.compile(r"([!-/:-@\[-`{-~])")
#: What changes text inside an image's description (its alt text) when it is parsed.
_ALT_SPECIAL = re.compile(r"([\\\[\]*_`<&])")


def literal(text: object) -> str:
    """``text`` as Markdown that shows it character for character (every ASCII punctuation
    character backslash-escaped): for names, labels and messages that come from outside."""
    return _ASCII_PUNCTUATION.sub(r"\\\1", str(text))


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
    """A paragraph of inline Markdown."""

    text: str


@dataclass(frozen=True)
class Table:
    """A table: a header row and rows of the same length (cells as inline Markdown)."""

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
    """A figure: a PNG beside the report, its caption (inline Markdown) and its alt text
    (plain text: what the figure shows, for a reader who cannot see it)."""

    path: str
    caption: str
    alt: str

    def __post_init__(self) -> None:
        if not _FIGURE_NAME.fullmatch(self.path):
            raise ValueError(f"Image {self.path!r}: not a plain .png file name")
        for name in ("caption", "alt"):
            if not getattr(self, name).strip():
                raise ValueError(f"Image {self.path}: empty {name}")


Block = Heading | Paragraph | Table | Image


# ------------------------------------------------------------------------------ Markdown

def _cell(text: str) -> str:
    """A pipe-table cell: one line, its ``|`` escaped (GFM unescapes them, in code too)."""
    return " ".join(text.split("\n")).replace("|", "\\|")


def _md_table(block: Table) -> str:
    lines = [block.caption, ""] if block.caption else []
    lines.append("| " + " | ".join(_cell(c) for c in block.header) + " |")
    lines.append("|" + "|".join(" --- " for _ in block.header) + "|")
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in block.rows]
    return "\n".join(lines)


def _md_block(block: Block) -> str:
    if isinstance(block, Heading):
        return "#" * block.level + " " + " ".join(block.text.split("\n"))
    if isinstance(block, Paragraph):
        return block.text
    if isinstance(block, Table):
        return _md_table(block)
    if isinstance(block, Image):
        alt = _ALT_SPECIAL.sub(r"\\\1", " ".join(block.alt.split()))
        return f"![{alt}]({block.path})\n\n{block.caption}"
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
        escaped), figures as ``![alt](file.png)`` followed by the caption: a Markdown
        reader finds the PNG files beside the report.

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
.table { overflow-x: auto; }
table { border-collapse: collapse; margin: 1em 0; }
caption { caption-side: top; text-align: left; font-style: italic; padding-bottom: 0.3em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; }
th { background: #eee; }
tbody tr:nth-child(even) { background: #fafafa; }
figure { margin: 1.5em 0; }
figure img { max-width: 100%; height: auto; }
figcaption { font-style: italic; color: #444; }
""".strip()

_ENV = Environment(autoescape=True, trim_blocks=True, lstrip_blocks=True,
                   keep_trailing_newline=True)
_ENV.filters["inline"] = lambda text: Markup(_MD.renderInline(text))
_TABLE = _ENV.from_string("""<div class="table"><table>
{% if t.caption %}<caption>{{ t.caption | inline }}</caption>
{% endif %}
<thead><tr>{% for c in t.header %}<th>{{ c | inline }}</th>{% endfor %}</tr></thead>
<tbody>
{% for row in t.rows %}
<tr>{% for c in row %}<td>{{ c | inline }}</td>{% endfor %}</tr>
{% endfor %}
</tbody>
</table></div>
""")
_FIGURE = _ENV.from_string("""<figure>
<img src="data:image/png;base64,{{ data }}" alt="{{ image.alt }}">
<figcaption>{{ image.caption | inline }}</figcaption>
</figure>
""")
_PAGE = _ENV.from_string("""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{{ title }}</title>
<style>
{{ css }}
</style>
</head>
<body>
<main>
{{ body }}
</main>
</body>
</html>
""")


def _figure(image: Image, figures_dir: Path) -> str:
    path = figures_dir / image.path
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ValueError(f"{path}: cannot embed the figure ({e.strerror or e})") from e
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        raise ValueError(f"{path}: not a PNG file")
    return _FIGURE.render(image=image, data=base64.b64encode(data).decode("ascii"))


def _html_block(block: Block, figures_dir: Path) -> str:
    if isinstance(block, Heading | Paragraph):
        return _MD.render(_md_block(block))
    if isinstance(block, Table):
        return _TABLE.render(t=block)
    if isinstance(block, Image):
        return _figure(block, figures_dir)
    raise TypeError(f"not a report block: {block!r}")


def to_html(blocks: Iterable[Block], title: str, figures_dir: Path) -> str:
    """The document as one self-contained HTML page: inline CSS, figures embedded, no
    scripts, nothing fetched.

    Parameters
    ----------
    blocks : iterable of Heading, Paragraph, Table, Image
    title : str
        The page's ``<title>``, plain text (the body holds only the blocks, as the
        Markdown does).
    figures_dir : Path
        Where the figures' PNG files are (the report's directory): each is embedded.

    Returns
    -------
    str
        An HTML5 page with a viewport tag: headings and paragraphs as markdown-it-py
        renders their Markdown, tables with a ``<caption>`` and a ``<thead>`` row (each
        cell's Markdown rendered inline, as GFM does), figures as ``<figure>`` holding an
        ``<img>`` with a ``data:image/png;base64`` source and its alt text, and a
        ``<figcaption>``.

    Raises
    ------
    TypeError
        For an object that is not a block.
    ValueError
        For a figure whose file cannot be read or is not a PNG (naming the file).
    """
    body = "".join(_html_block(b, Path(figures_dir)) for b in blocks)
    return _PAGE.render(title=title, css=Markup(_CSS), body=Markup(body.rstrip("\n")))
