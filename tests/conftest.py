"""Checks shared across the test packages: a report page that travels alone."""

from __future__ import annotations

import base64
import shutil
from html.parser import HTMLParser
from pathlib import Path

import pytest


class _Page(HTMLParser):
    """Every <img> (its attributes, whether it sits in a <figure>), every <figure>'s
    caption text, and the <meta> tags."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[dict] = []
        self.figures: list[dict] = []
        self.metas: list[dict] = []
        self.links: list[dict] = []
        self._figure: dict | None = None
        self._in_caption = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "figure":
            self._figure = {"images": 0, "caption": ""}
            self.figures.append(self._figure)
        elif tag == "img":
            self.images.append(a | {"in_figure": self._figure is not None})
            if self._figure is not None:
                self._figure["images"] += 1
        elif tag == "figcaption":
            self._in_caption = self._figure is not None
        elif tag == "meta":
            self.metas.append(a)
        elif tag in ("link", "script", "iframe", "object"):
            self.links.append(a | {"tag": tag})

    def handle_endtag(self, tag):
        if tag == "figcaption":
            self._in_caption = False
        elif tag == "figure":
            self._figure = None

    def handle_data(self, data):
        if self._in_caption and self._figure is not None:
            self._figure["caption"] += data


def _travels(report_html: Path, elsewhere: Path) -> _Page:
    """Copy ``report_html`` alone into ``elsewhere`` and check that everything it shows is
    inside it: each image a PNG data URI with alt text, in a figure with a caption, the
    viewport tag present, nothing fetched. Returns the parsed page."""
    elsewhere.mkdir(parents=True, exist_ok=True)
    copy = Path(shutil.copy(report_html, elsewhere / "report.html"))
    assert sorted(p.name for p in elsewhere.iterdir()) == ["report.html"]
    page = _Page()
    page.feed(copy.read_text(encoding="utf-8"))
    assert page.images, "no figure in the report"
    for img in page.images:
        src, alt = img.get("src") or "", img.get("alt") or ""
        assert src.startswith("data:image/png;base64,"), src[:60]
        assert base64.b64decode(src.split(",", 1)[1], validate=True)[:8] == \
            b"\x89PNG\r\n\x1a\n"
        assert alt.strip(), f"empty alt on {src[:40]}"
        assert img["in_figure"], f"an image outside a <figure>: {alt}"
    assert all(f["images"] == 1 and f["caption"].strip() for f in page.figures), page.figures
    assert len(page.figures) == len(page.images)
    assert any(m.get("name") == "viewport" and "width=device-width" in m.get("content", "")
               for m in page.metas)
    assert not page.links, page.links
    return page


@pytest.fixture
def travels():
    """``travels(report_html, elsewhere)``: the checks of a self-contained report page."""
    return _travels
