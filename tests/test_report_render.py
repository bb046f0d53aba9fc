"""Report rendering (Markdown library, table of contents) and the figures of report/plots."""

import base64
import re

import numpy as np
import pytest

from ionocraft.report import plots
from ionocraft.report.document import (
    Document,
    Figure,
    Heading,
    Paragraph,
    Table,
    escape_powers,
    render_block,
    slugify,
)


def test_powers_are_not_bold_and_emphasis_renders():
    html = render_block("cos(theta)**2 + sin(phi)**2 and x**2 + y**-1, *tilted* **bold**")
    assert "<strong>bold</strong>" in html and "<em>tilted</em>" in html
    assert "cos(theta)**2 + sin(phi)**2 and x**2 + y**-1" in html
    assert html.count("<strong>") == 1
    # inside code spans nothing is escaped
    assert render_block("`a**2`") == "<p><code>a**2</code></p>"
    assert escape_powers("`x**2` x**2") == r"`x**2` x\*\*2"
    # bold next to punctuation and numbers is still bold
    html = render_block("**holds**. Only **10** robots, **2**-fold, a**b**c")
    assert html.count("<strong>") == 4


def test_html_escapes_raw_html_and_renders_links_and_code():
    html = render_block("<script>alert(1)</script> <= 2.5 ms, see [docs](https://x.y) `f(x)`")
    assert "<script>" not in html and "&lt;script&gt;" in html and "&lt;= 2.5 ms" in html
    assert "<a href=\"https://x.y\">docs</a>" in html and "<code>f(x)</code>" in html


def test_document_toc_tables_and_embedded_figures(tmp_path):
    png = plots.plot_euler_angles(np.linspace(0, 1, 11), np.zeros(11), np.zeros(11),
                                  np.zeros(11), tmp_path / "f.png")
    doc = Document("Report *one*")
    doc.add(Heading("Table II: yaw rate vs eps"))
    doc.add(Paragraph("Result **holds**; `tables/x.csv` has the rows."))
    doc.add(Heading("Details", 3))
    doc.add(Table(["eps (s)", "yaw *ours*"], [["0.01", "2.0 | 2.1"], ["0.02", "`3.9`"]],
                  caption="Caption with *emphasis*."))
    doc.add(Heading("Table II: yaw rate vs eps"))  # duplicate heading: unique anchor
    doc.add(Figure(png, "Angles, **bold** caption."))
    html = doc.to_html()
    assert "<nav class='toc'>" in html
    assert "href='#table-ii-yaw-rate-vs-eps'" in html and "href='#details'" in html
    assert "id='table-ii-yaw-rate-vs-eps-1'" in html
    assert "<caption>Caption with <em>emphasis</em>.</caption>" in html
    assert "<th>yaw <em>ours</em></th>" in html and "<td>2.0 | 2.1</td>" in html
    assert "<td><code>3.9</code></td>" in html
    m = re.search(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", html)
    assert m and base64.b64decode(m.group(1)) == png.read_bytes()
    assert "<figcaption>Angles, <strong>bold</strong> caption.</figcaption>" in html
    md = doc.to_markdown(relative_to=tmp_path)
    assert "- [Table II: yaw rate vs eps](#table-ii-yaw-rate-vs-eps)" in md
    assert "  - [Details](#details)" in md
    assert "| 0.01 | 2.0 \\| 2.1 |" in md and "![Angles, bold caption.](f.png)" in md


def test_slugify_matches_github():
    assert slugify("MBRL learning curves over seeds (Fig. yaw-learn)") == \
        "mbrl-learning-curves-over-seeds-fig-yaw-learn"
    assert slugify("Crash rates: sliding-mode vs naive reward") == \
        "crash-rates-sliding-mode-vs-naive-reward"
    assert slugify("`code` and *em*") == "code-and-em"


@pytest.fixture
def captured(monkeypatch):
    """Figures as they are closed (the plot functions close what they save)."""
    figs = []
    close = plots.plt.close

    def keep(fig=None):
        figs.append(fig)
        close(fig)

    monkeypatch.setattr(plots.plt, "close", keep)
    return figs


def test_euler_plot_marks_the_crash_limit(tmp_path, captured):
    t = np.linspace(0, 2, 201)
    plots.plot_euler_angles(t, 0.1 * t, 0.2 * np.sin(t), 0.2 * np.cos(t), tmp_path / "e.png")
    ax = captured[-1].axes[0]
    levels = sorted(ln.get_ydata()[0] for ln in ax.lines if ln.get_linestyle() == "--")
    assert levels == [-45.0, 45.0]
    assert "crash limit" in " ".join(t.get_text() for t in ax.get_legend().get_texts())


def test_loop_area_of_a_circle_and_loop_figure(tmp_path, captured):
    w, a, dt = 2 * np.pi, 0.1, 0.001
    t = np.arange(0, 5 + dt / 2, dt)
    theta, phi = a * np.cos(w * t), a * np.sin(w * t)
    assert plots.loop_area_rate(theta, phi, dt) == pytest.approx(-0.5 * a * a * w, rel=1e-3)
    states = np.zeros((len(t), 12))
    states[:, 4], states[:, 5] = theta, phi
    states[:, 3] = -0.5 * a * a * w * t
    path = plots.plot_attitude_loop(states, tmp_path / "loop.png", dt_s=dt, title="circle")
    assert path.is_file()
    ax = captured[-1].axes[0]
    text = " ".join(t.get_text() for t in ax.texts)
    deg = np.degrees(-0.5 * a * a * w)
    assert f"loop-area rate {deg:+.2f} deg/s" in text and f"mean yaw rate {deg:+.2f}" in text
    assert ax.get_xlabel().startswith("pitch") and ax.get_ylabel().startswith("roll")
    with pytest.raises(ValueError, match="states must be"):
        plots.plot_attitude_loop(np.zeros((5, 3)), tmp_path / "x.png")


def test_integer_ticks(captured):
    fig, ax = plots.plt.subplots()
    ax.plot([0, 1, 2, 3], [1, 2, 3, 4])
    plots.integer_ticks(ax)
    fig.canvas.draw()
    ticks = ax.get_xticks()
    assert np.allclose(ticks, np.round(ticks))
    plots.plt.close(fig)


def _lie_rows(preset, scale):
    from ionocraft.experiments.lie_table import PAPER_TABLE_II

    rows = []
    for r in PAPER_TABLE_II:
        rows.append({"eps_s": r["eps_s"], "phase": 1, "yaw_rate_deg_s": r["yaw_rate_deg_s"]
                     * scale, "stop_time_s": r["stop_time_s"] / scale,
                     "paper_yaw_rate_deg_s": r["yaw_rate_deg_s"],
                     "paper_stop_time_s": r["stop_time_s"], "within_tolerance": scale == 1,
                     "max_attitude_deg": 45.0, "crashed": True})
    return {"preset": preset, "phases": {"1": rows, "0": rows}}


def test_table2_has_one_row_of_panels_per_preset(tmp_path, monkeypatch):
    """The paper preset (2-13 deg/s) and the physical preset (hundreds) get separate
    panels, each with its own y-axis; the report renders with a table of contents."""
    from ionocraft.report import reproduction

    figs = []
    close = reproduction.plt.close
    monkeypatch.setattr(reproduction.plt, "close", lambda fig=None: (figs.append(fig),
                                                                     close(fig)))
    res = {"lie_table/paper": _lie_rows("paper", 1.0),
           "lie_table/physical": _lie_rows("physical", 24.0)}
    md = reproduction.write_report(tmp_path, res, quick=True)
    fig = next(f for f in figs if f is not None and len(f.axes) == 4)
    yaw_paper, _, yaw_phys, _ = fig.axes
    assert "paper" in yaw_paper.get_title() and "physical" in yaw_phys.get_title()
    assert yaw_paper.get_ylim()[1] < 20 < 300 < yaw_phys.get_ylim()[1]
    assert any("paper Table II" in t.get_text()
               for t in yaw_paper.get_legend().get_texts())
    html = (tmp_path / "report.html").read_text()
    assert "<nav class='toc'>" in html and "data:image/png;base64," in html
    assert "**Contents**" in md.read_text()


def test_flight_figures_say_when_the_run_folder_is_absent(tmp_path):
    """Result files copied without their run folders (the committed units): the figures
    that read a run's flights say why they are not drawn, naming the unit."""
    from ionocraft.report.document import Document
    from ionocraft.report.mbrl_section import _mimic, _response

    doc = Document("t")
    res = {"mbrl/mimic/attitude/seed0": {}, "mbrl/learning_curve/nominal/seed0": {}}
    _mimic(doc, res, tmp_path)
    _response(doc, res, tmp_path)
    text = doc.to_markdown()
    for key in res:
        assert f"Not drawn for {key}: it is drawn from the run's flights" in text
    assert "Could not draw" not in text


def _png_text(path):
    from PIL import Image

    with Image.open(path) as im:
        return dict(im.text)


def test_saved_figures_record_legend_size_points_and_percentages(tmp_path):
    """save_figure's PNG text chunks, which the browser test of the report reads."""
    fig, ax = plots.plt.subplots(figsize=(4, 3))
    ax.plot([0, 1, 2], [1, 2, 3], label="a line")
    ax.legend(fontsize=7)
    ax.text(0.5, 0.5, "118 % of the limit", transform=ax.transAxes)
    meta = _png_text(plots.save_figure(fig, tmp_path / "f.png", dpi=144))
    assert float(meta[plots.META_LEGEND_PX]) == pytest.approx(7 * 144 / 72)
    assert meta[plots.META_POINTS] == "3" and meta[plots.META_PERCENT] == "118"
    assert plots.META_NOTE not in meta
    # one point: the figure says so instead of showing a lone dot
    fig, ax = plots.plt.subplots()
    ax.plot([10.0], [float("nan")], "o-")
    meta = _png_text(plots.save_figure(fig, tmp_path / "g.png"))
    assert meta[plots.META_POINTS] == "0" and "not enough data" in meta[plots.META_NOTE]


def test_yaw_limit_figure_of_one_window_says_why_there_is_no_curve(tmp_path):
    """The quick run measures one window: no single point on log axes, a note instead."""
    from ionocraft.records import YAW_RATE
    from ionocraft.report.yaw_limit_section import _plot_limits

    rows = [{"preset": p, "collective": "free", "enforce": "substep", "window_deg": 10.0,
             YAW_RATE: 13.8, "predicted_deg_s": 12.0} for p in ("paper", "physical")]
    meta = _png_text(_plot_limits(rows, tmp_path / "yaw_limit.png"))
    assert meta[plots.META_POINTS] == "1" and "one window measured" in meta[plots.META_NOTE]
    rows += [r | {"window_deg": 20.0} for r in rows]
    assert plots.META_NOTE not in _png_text(_plot_limits(rows, tmp_path / "two.png"))


def test_tables_scroll_in_their_own_box():
    doc = Document("t").add(Table(["a"] * 30, [["1"] * 30], caption="wide"))
    html = doc.to_html()
    assert "<div class='table-wrap'><table><caption>wide</caption>" in html
    assert "div.table-wrap{overflow-x:auto" in html
