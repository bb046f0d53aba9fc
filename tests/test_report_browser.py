"""The HTML report in a real browser: headless Chromium at 1280 px, through Playwright.

The report is written by ``ionocraft report`` (:func:`ionocraft.report.reproduction.write_report`)
from the units committed under ``docs/results/*/units/`` (gathered as ``docs/gen_results.py``
does), with the bootstrap bands drawn from fewer resamples so the page builds in seconds (the
bands' values move a little; the page's layout, tables and figures do not). Checked on the
rendered page:

* no table widens the page: ``document.scrollWidth`` <= the viewport, and each table sits in
  a box (``div.table-wrap``) no wider than the page, which scrolls when the table is wider;
* every figure's legend is legible: the smallest legend font the figure drew
  (:data:`~ionocraft.report.plots.META_LEGEND_PX`, image pixels) times the image's displayed
  width over its pixel width is at least :data:`MIN_LEGEND_SCREEN_PX`;
* no figure is empty or a single point: each image decodes (``naturalWidth > 0``), and each
  draws at least two data points in some panel (:data:`~ionocraft.report.plots.META_POINTS`)
  or says on the figure why it could not (:data:`~ionocraft.report.plots.META_NOTE`);
* no percentage above 100 is shown without its explanation: every ``N %`` > 100 in the page's
  text, and in a figure's own text (:data:`~ionocraft.report.plots.META_PERCENT`), has in its
  block (the table with its caption and header, the paragraph, list item or figure caption) a
  sentence about values above 100 % (:data:`EXPLAINS_OVER_100`).

Chromium is the system's (Debian's ``chromium`` package, or ``$IONOCRAFT_CHROMIUM``), driven
through Playwright's ``executable_path``: ``playwright install`` is never needed. Without
either, the tests skip, saying which is missing (CI sets ``IONOCRAFT_REQUIRE_BROWSER=1``, and
then they fail).
"""

from __future__ import annotations

import base64
import io
import os
import re
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VIEWPORT_PX = 1280
MIN_LEGEND_SCREEN_PX = 9.0
"""Smallest legend text height (CSS px, at the 1280 px viewport) counted as legible."""
EXPLAINS_OVER_100 = re.compile(r"\b(above|over|exceeds?|exceeding|more than|beyond) 100 %",
                               re.IGNORECASE)
"""A sentence explaining why a percentage can be above 100 (the block must contain one)."""
BOOTSTRAP_RESAMPLES = 40


def _chromium() -> str | None:
    for cand in (os.environ.get("IONOCRAFT_CHROMIUM"), "chromium", "chromium-browser",
                 "google-chrome"):
        if cand and (found := shutil.which(cand)):
            return found
    return None


REQUIRED = os.environ.get("IONOCRAFT_REQUIRE_BROWSER", "") not in ("", "0")
"""CI sets ``IONOCRAFT_REQUIRE_BROWSER=1`` (``.ci/run``): a missing browser then fails the
tests instead of skipping them."""
try:
    from playwright import sync_api
except ImportError:
    if REQUIRED:
        raise
    pytest.skip("playwright is not installed (pip install playwright; the browser itself is "
                "the system's chromium, see this module's doc)", allow_module_level=True)
CHROMIUM = _chromium()
if CHROMIUM is None:
    if REQUIRED:
        raise RuntimeError("IONOCRAFT_REQUIRE_BROWSER is set but no Chromium executable was "
                           "found (apt-get install chromium, or set IONOCRAFT_CHROMIUM)")
    pytest.skip("no Chromium executable (apt-get install chromium, or set IONOCRAFT_CHROMIUM "
                "to one)", allow_module_level=True)


@pytest.fixture(scope="module")
def report_html(tmp_path_factory) -> Path:
    """report.html written from the committed units."""
    from ionocraft.analysis import learning
    from ionocraft.report.reproduction import write_report

    sys.path.insert(0, str(ROOT / "docs"))
    try:
        import gen_results
    finally:
        sys.path.remove(str(ROOT / "docs"))
    run = gen_results.gather(tmp_path_factory.mktemp("report") / "committed")
    full = learning.hierarchical_bootstrap

    def fewer(groups, stat=learning.np.median, n_boot=2000, seed=0, level=0.95):
        return full(groups, stat, min(n_boot, BOOTSTRAP_RESAMPLES), seed, level)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(learning, "hierarchical_bootstrap", fewer)
        write_report(run, source="the committed units (browser test)")
    return run / "report.html"


@pytest.fixture(scope="module")
def page(report_html):
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM,
                                    args=["--no-sandbox", "--disable-gpu"])
        try:
            pg = browser.new_page(viewport={"width": VIEWPORT_PX, "height": 900})
            pg.goto(report_html.as_uri(), wait_until="load")
            yield pg
        finally:
            browser.close()


def _png_text(data_uri: str) -> dict[str, str]:
    from PIL import Image

    raw = base64.b64decode(data_uri.split(",", 1)[1])
    with Image.open(io.BytesIO(raw)) as im:
        return dict(getattr(im, "text", {}))


def _figures(page) -> list[dict]:
    return page.evaluate("""() => [...document.querySelectorAll('figure')].map(f => {
        const img = f.querySelector('img');
        return {caption: (f.querySelector('figcaption') || {}).innerText || '',
                src: img ? img.src : '', complete: img ? img.complete : false,
                natural: img ? img.naturalWidth : 0, naturalH: img ? img.naturalHeight : 0,
                shown: img ? img.getBoundingClientRect().width : 0};
    })""")


def test_no_table_widens_the_page(page):
    sizes = page.evaluate("""() => ({scroll: document.documentElement.scrollWidth,
                                      inner: window.innerWidth,
                                      body: document.body.clientWidth})""")
    tables = page.evaluate("""() => [...document.querySelectorAll('table')].map(t => {
        const box = t.parentElement, b = box.getBoundingClientRect(),
              r = t.getBoundingClientRect();
        return {caption: (t.caption || {}).innerText || t.rows[0].innerText,
                wrapped: box.classList.contains('table-wrap'),
                overflow: getComputedStyle(box).overflowX,
                boxLeft: b.left, boxRight: b.right, tableWidth: r.width,
                boxWidth: box.clientWidth, scrolls: box.scrollWidth > box.clientWidth};
    })""")
    assert tables, "the report has no tables"
    failures = []
    for t in tables:
        name = t["caption"][:60]
        if not t["wrapped"]:
            failures.append(f"table not in a div.table-wrap: {name}")
        elif t["boxRight"] > sizes["inner"] or t["boxLeft"] < 0:
            failures.append(f"table box leaves the page ({t['boxLeft']:.0f}-"
                            f"{t['boxRight']:.0f} px): {name}")
        elif t["tableWidth"] > t["boxWidth"] + 1 and t["overflow"] not in ("auto", "scroll"):
            failures.append(f"table wider than its box, which does not scroll: {name}")
    assert sizes["scroll"] <= sizes["inner"], \
        f"the page is {sizes['scroll']} px wide in a {sizes['inner']} px window"
    assert not failures, "\n".join(failures)


def test_every_figure_legend_is_legible(page):
    failures, legends = [], 0
    for f in _figures(page):
        meta = _png_text(f["src"])
        if "ionocraft:min_legend_px" not in meta or not f["natural"]:
            continue
        legends += 1
        screen = float(meta["ionocraft:min_legend_px"]) * f["shown"] / f["natural"]
        if screen < MIN_LEGEND_SCREEN_PX:
            failures.append(f"legend text {screen:.1f} px on screen "
                            f"({meta['ionocraft:min_legend_px']} px in a {f['natural']} px "
                            f"image shown {f['shown']:.0f} px wide): {f['caption'][:60]}")
    assert legends, "no figure recorded a legend size (figures not saved by save_figure?)"
    assert not failures, "\n".join(failures)


def test_no_figure_is_empty_or_a_single_point(page):
    figs = _figures(page)
    assert figs, "the report has no figures"
    failures = []
    for f in figs:
        name = f["caption"][:60]
        if not f["src"].startswith("data:image/png"):
            failures.append(f"no embedded image: {name}")
            continue
        if not (f["complete"] and f["natural"] > 0 and f["naturalH"] > 0):
            failures.append(f"image does not load: {name}")
            continue
        meta = _png_text(f["src"])
        points = int(meta.get("ionocraft:max_points", "-1"))
        if points < 0:
            failures.append(f"figure records no point count (not saved by save_figure): {name}")
        elif points < 2 and "ionocraft:note" not in meta:
            failures.append(f"figure draws {points} data point(s) and no note: {name}")
    assert not failures, "\n".join(failures)


def test_percentages_above_100_are_explained(page):
    found = page.evaluate(r"""() => {
        const out = [], walker = document.createTreeWalker(document.body,
                                                           NodeFilter.SHOW_TEXT);
        for (let n = walker.nextNode(); n; n = walker.nextNode()) {
            for (const m of n.textContent.matchAll(/(\d+(?:\.\d+)?)\s*%/g)) {
                if (parseFloat(m[1]) <= 100) continue;
                const el = n.parentElement, table = el.closest('table');
                const block = table || el.closest('p, li, figcaption, h1, h2, h3, h4') || el;
                let context = block.innerText;
                if (table) context = ((table.caption || {}).innerText || '') + ' ' +
                    (table.tHead ? table.tHead.innerText : '');
                out.push({value: m[0], block: block.tagName, context: context,
                          where: block.innerText.slice(0, 80)});
            }
        }
        return out;
    }""")
    failures = [f"{f['value']} in a {f['block']} without an explanation of values above "
                f"100 %: {f['where']!r}" for f in found
                if not EXPLAINS_OVER_100.search(f["context"])]
    for f in _figures(page):
        pct = _png_text(f["src"]).get("ionocraft:max_percent")
        if pct and float(pct) > 100 and not EXPLAINS_OVER_100.search(f["caption"]):
            failures.append(f"figure shows {pct} % without an explanation of values above "
                            f"100 % in its caption: {f['caption'][:60]}")
    assert failures == [], f"{len(failures)} unexplained:\n" + "\n".join(failures[:30])
