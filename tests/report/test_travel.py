"""A report that travels: ``report.html`` copied alone elsewhere still shows every figure
(embedded, with alt text and a caption), while ``report.md`` links the PNG files."""

from __future__ import annotations

import re

from report.trade import build_report


def test_a_trade_report_copied_alone_shows_every_figure(tmp_path, travels):
    from sunstrip.trade_job import _rows, build_tasks
    from validation.trade import FIGURES
    from validation.trade_schema import plan_study

    study = tmp_path / "study.toml"
    study.write_text('[vary]\n"ccd.pitch_um" = [20.0, 27.0]\n')
    plan = plan_study(study)
    tasks = build_tasks(plan, ("analytic",))
    figures = dict.fromkeys(FIGURES, 1.0)   # the writer's input: any finite figures do
    rows = list(_rows(plan, tasks, {t.hash: {"figures": figures} for t in tasks}))
    out = tmp_path / "out"
    out.mkdir()
    markdown, html = build_report(out, plan, rows, computed=len(rows), cached=0, failed=0,
                                  wall_s=1.0)
    (out / "report.html").write_text(html, encoding="utf-8")
    linked = re.findall(r"^!\[[^\]\n]+\]\(([\w.-]+\.png)\)$", markdown, re.MULTILINE)
    assert linked == ["pareto.png", "vs_ccd_pitch_um.png"]
    assert all((out / name).read_bytes()[:4] == b"\x89PNG" for name in linked)
    page = travels(out / "report.html", tmp_path / "elsewhere")
    assert len(page.images) == len(linked)
    assert "Pareto front" in page.figures[0]["caption"]
