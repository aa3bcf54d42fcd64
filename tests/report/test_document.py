"""Tests for report.document: the same document as Markdown and as one HTML page that
travels alone (figures embedded, alt text and captions, a viewport tag)."""

from __future__ import annotations

import re
from html import unescape
from html.parser import HTMLParser

import pytest
from markdown_it import MarkdownIt

from report.document import Heading, Image, Paragraph, Table, literal, to_html, to_markdown

PNG = b"\x89PNG\r\n\x1a\n" + bytes(range(40))

DOC = (
    Heading("Results & " + literal("<summary> of my_scene*"), level=1),
    Paragraph("Max error **below 2\"** with `threshold_centroid` and a < b & c | d."),
    Heading("Table", level=3),
    Table(("quantity", "value | unit"),
          (("max error", "1.3\""), ("3σ", "< 1.2\" & more"), ("code", "`a|b`")),
          caption="The paper's **table**"),
    Image("fig4.png", caption="Fig. 4: **output** against angle",
          alt="The output against the true angle over 5 arcmin"),
)


@pytest.fixture
def figures_dir(tmp_path):
    (tmp_path / "fig4.png").write_bytes(PNG)
    return tmp_path


class _Cells(HTMLParser):
    """The text of each table cell, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.cells: list[str] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        if tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.cells.append("".join(self._cell))
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _cells(page: str) -> list[str]:
    parser = _Cells()
    parser.feed(page)
    return parser.cells


def test_markdown_headings_table_and_a_linked_figure() -> None:
    md = to_markdown(DOC)
    lines = md.splitlines()
    assert lines[0] == "# Results & \\<summary\\> of my\\_scene\\*"
    assert "### Table" in lines
    assert "| quantity | value \\| unit |" in lines and "| --- | --- |" in lines
    assert "| code | `a\\|b` |" in lines
    # Markdown readers find the PNG beside the report; the caption follows it
    i = lines.index("![The output against the true angle over 5 arcmin](fig4.png)")
    assert lines[i + 2] == "Fig. 4: **output** against angle"
    assert md.endswith("\n") and not md.endswith("\n\n")


def test_html_embeds_the_figure_with_alt_caption_and_a_viewport(figures_dir) -> None:
    page = to_html(DOC, "Report <draft> & notes", figures_dir)
    assert page.startswith("<!DOCTYPE html>")
    assert '<meta name="viewport" content="width=device-width, initial-scale=1">' in page
    assert "<title>Report &lt;draft&gt; &amp; notes</title>" in page
    assert "<style>" in page and "<script" not in page and "<link" not in page
    # raw HTML in the text is shown, never passed through; literal() keeps * and _ as text
    assert "<h1>Results &amp; &lt;summary&gt; of my_scene*</h1>" in page
    assert "<strong>below 2&quot;</strong>" in page and "<code>threshold_centroid</code>" in page
    assert "a &lt; b &amp; c | d." in page
    assert "<caption>The paper's <strong>table</strong></caption>" in page
    assert "<thead><tr><th>quantity</th><th>value | unit</th></tr></thead>" in page
    assert re.search(r'<figure>\s*<img src="data:image/png;base64,[A-Za-z0-9+/=]+" '
                     r'alt="The output against the true angle over 5 arcmin">\s*'
                     r"<figcaption>Fig. 4: <strong>output</strong> against angle</figcaption>"
                     r"\s*</figure>", page)
    assert "fig4.png" not in page                            # nothing points outside it


def test_the_html_cells_are_those_markdown_it_reads_from_the_markdown(figures_dir) -> None:
    """One document, two writers: the .md read back as GFM gives the page's cells."""
    table = DOC[3]
    expected = [c.replace("`", "") for c in table.header + sum(table.rows, ())]
    assert _cells(to_html(DOC, "t", figures_dir)) == expected
    gfm = MarkdownIt("commonmark", {"html": False}).enable("table")
    assert _cells(gfm.render(to_markdown(DOC))) == expected


def test_literal_shows_every_character() -> None:
    text = "# a_b *c* [d](e) `f` <g> & 1. \\ |"
    md = MarkdownIt("commonmark", {"html": False})
    assert md.renderInline(literal(text)) == "# a_b *c* [d](e) `f` &lt;g&gt; &amp; 1. \\ |"
    assert md.render(literal("# not a heading")) == "<p># not a heading</p>\n"
    # a figure's alt text reads back from the Markdown as it was given
    alt = "a [b] *c* _d_ `e` <f> & g\\h, 5-95 %: the paper's 2\" ![x](y)"
    page = md.render(to_markdown([Image("x.png", "c", alt)]))
    assert unescape(re.search(r'alt="([^"]*)"', page)[1]) == alt


def test_blocks_validate(figures_dir) -> None:
    with pytest.raises(ValueError):
        Heading("x", level=7)
    with pytest.raises(ValueError):
        Table(("a", "b"), (("1",),))
    table = Table(["a"], [["1"], [2]])                      # lists coerced to tuples of str
    assert table.rows == (("1",), ("2",)) and table.header == ("a",)
    assert hash(table)
    for bad in (dict(caption="", alt="a"), dict(caption="c", alt=" ")):
        with pytest.raises(ValueError, match="empty"):
            Image("f.png", **bad)
    for path in ("../f.png", "f.svg", "a b.png", "dir/f.png"):
        with pytest.raises(ValueError, match=r"plain \.png"):
            Image(path, "c", "a")
    with pytest.raises(TypeError):
        to_markdown(["not a block"])
    with pytest.raises(TypeError):
        to_html([42], "x", figures_dir)


def test_a_missing_or_foreign_figure_names_its_file(figures_dir) -> None:
    with pytest.raises(ValueError, match=r"gone\.png: cannot embed the figure"):
        to_html([Image("gone.png", "c", "a")], "t", figures_dir)
    (figures_dir / "text.png").write_text("not a png")
    with pytest.raises(ValueError, match=r"text\.png: not a PNG file"):
        to_html([Image("text.png", "c", "a")], "t", figures_dir)
