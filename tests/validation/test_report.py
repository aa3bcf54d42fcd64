"""Tests for validation.report: the same document as Markdown and as one HTML page."""

from __future__ import annotations

import re
from html.parser import HTMLParser

import pytest

from validation.report import Heading, Image, Paragraph, Table, to_html, to_markdown

DOC = (
    Heading("Results & <summary>", level=1),
    Paragraph("Max error **below 2\"** with `threshold_centroid` and a < b & c | d."),
    Heading("Table", level=3),
    Table(("quantity", "value | unit"),
          (("max error", "1.3\""), ("3σ", "< 1.2\" & more"), ("code", "`a|b`")),
          caption="The paper's **table**"),
    Image("figures/fig4.png", caption="Fig. 4 <output>"),
)


class _Collect(HTMLParser):
    """Record the tags, the text in each cell and the attributes of images."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.cells: list[str] = []
        self.images: list[dict[str, str | None]] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag in ("td", "th"):
            self._cell = []
        if tag == "img":
            self.images.append(dict(attrs))

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.cells.append("".join(self._cell))
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _md_cells(markdown: str) -> list[str]:
    cells = []
    for line in markdown.splitlines():
        if line.startswith("|") and not re.fullmatch(r"\|( --- \|)+", line):
            inner = line[2:-2]
            cells += [c.replace("\\|", "|") for c in re.split(r" (?<!\\)\| ", inner)]
    return cells


def _md_plain(cell: str) -> str:
    """What GitHub shows for a cell of the writer's output (entities, escapes, marks)."""
    cell = re.sub(r"\\([\\*_\[\]`])", r"\1", cell.replace("**", "").replace("`", ""))
    return cell.replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")


def test_markdown_headings_table_and_image() -> None:
    md = to_markdown(DOC)
    lines = md.splitlines()
    assert lines[0] == "# Results &amp; &lt;summary&gt;"
    assert "### Table" in lines
    assert "| quantity | value \\| unit |" in lines
    assert "| --- | --- |" in lines
    assert "| code | `a\\|b` |" in lines
    assert "![Fig. 4 &lt;output&gt;](figures/fig4.png)" in lines
    assert "Max error **below 2\"** with `threshold_centroid` and a &lt; b &amp; c | d." in lines
    assert "<" not in md.replace("&lt;", "")                # no raw HTML gets through
    assert md.endswith("\n") and not md.endswith("\n\n")


def test_html_escapes_and_structure() -> None:
    page = to_html(DOC, title="Report <draft> & notes")
    assert page.startswith("<!DOCTYPE html>")
    assert "<title>Report &lt;draft&gt; &amp; notes</title>" in page
    assert "<style>" in page and "<script" not in page and "<link" not in page
    assert "<h1>Results &amp; &lt;summary&gt;</h1>" in page
    assert "<h3>Table</h3>" in page
    assert "<strong>below 2&quot;</strong>" in page
    assert "<code>threshold_centroid</code>" in page
    assert "a &lt; b &amp; c | d." in page
    assert "<thead><tr><th>quantity</th><th>value | unit</th></tr></thead>" in page
    assert "<caption>The paper&#x27;s <strong>table</strong></caption>" in page
    assert re.search(r"<figure>\s*<img src=\"figures/fig4.png\" alt=\"Fig. 4 &lt;output&gt;\">"
                     r"\s*<figcaption>Fig. 4 &lt;output&gt;</figcaption>\s*</figure>", page)
    parser = _Collect()
    parser.feed(page)
    assert parser.tags.count("tr") == 4 and parser.tags.count("th") == 2
    assert parser.images == [{"src": "figures/fig4.png", "alt": "Fig. 4 <output>"}]


def test_same_cells_in_both() -> None:
    parser = _Collect()
    parser.feed(to_html(DOC, title="t"))
    table = DOC[3]
    expected = [c.replace("`", "") for c in table.header + sum(table.rows, ())]
    assert parser.cells == expected
    assert [_md_plain(c) for c in _md_cells(to_markdown(DOC))] == expected


def test_markdown_escapes_literal_marks() -> None:
    md = to_markdown([Paragraph("# not a heading\n2 * 3 = [6] a_b_c")])
    assert md == "\\# not a heading\n2 \\* 3 = \\[6\\] a\\_b\\_c\n"
    html_page = to_html([Paragraph("2 * 3 <b>")], title="x")
    assert "<p>2 * 3 &lt;b&gt;</p>" in html_page


def test_blocks_validate() -> None:
    with pytest.raises(ValueError):
        Heading("x", level=7)
    with pytest.raises(ValueError):
        Table(("a", "b"), (("1",),))
    table = Table(["a"], [["1"], [2]])                      # lists coerced to tuples of str
    assert table.rows == (("1",), ("2",)) and table.header == ("a",)
    assert hash(table)
    with pytest.raises(TypeError):
        to_markdown(["not a block"])
    with pytest.raises(TypeError):
        to_html([42], title="x")
