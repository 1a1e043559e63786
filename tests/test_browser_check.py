"""tools/browser_check.py: it fails on a page seeded with each defect class, and passes a clean page.

The pages are rendered by the real headless Chromium (Debian's ``chromium``), offline, with the
book's own local MathJax.  Without chromium these tests are skipped, except where
``KINCAL_REQUIRE_BROWSER=1`` (CI installs chromium and sets it), where they fail.
"""

from __future__ import annotations

import base64
import importlib.util
import os
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("browser_check", ROOT / "tools" / "browser_check.py")
browser_check = importlib.util.module_from_spec(spec)
sys.modules["browser_check"] = browser_check
spec.loader.exec_module(browser_check)

if browser_check.find_chromium() is None:
    if os.environ.get("KINCAL_REQUIRE_BROWSER") == "1":
        raise RuntimeError("KINCAL_REQUIRE_BROWSER=1 but chromium is not installed (apt-get install -y chromium)")
    pytest.skip("chromium is not installed (apt-get install -y chromium)", allow_module_level=True)

#: A 1x1 PNG.
PIXEL = base64.b64decode("iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8DwHwAFBQIAX8jx0gAAAABJRU5ErkJggg==")


def _mathjax_dir() -> Path | None:
    try:
        import mathjax
    except ImportError:
        return None
    path = Path(mathjax.__file__).parent / "static" / "mathjax" / "es5"
    return path if (path / "tex-chtml.js").exists() else None


def page(body: str, *, math: bool = False) -> str:
    script = '<script defer src="_static/_mathjax/tex-chtml.js"></script>' if math else ""
    return (f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>t</title>{script}</head>'
            f'<body style="margin:0"><main>{body}</main></body></html>')


CLEAN = page(
    '<p>An equation <span class="math notranslate nohighlight">\\(x^2 \\approx 1.41\\)</span>.</p>'
    '<div class="math notranslate nohighlight"><span class="eqno">(III.7)</span>\\[Y = J X\\]</div>'
    '<img src="pixel.png" alt="a pixel">'
    '<div style="overflow-x:auto; max-width:600px"><pre style="width:3000px">a wide listing, but it scrolls</pre></div>'
    '<table><thead><tr><th></th><th>mean [mm]</th></tr></thead><tbody><tr><th>ekf</th><td>—</td></tr>'
    '<tr><th>lm</th><td>0.012</td></tr></tbody></table>'
    '<div class="cell_output"><div class="output text_plain"><pre>unidentifiable at nominal: d2 - d3</pre></div></div>'
    '<figure class="memoir-table-3"><figcaption><span class="caption-number">Table 3 </span>regenerated</figcaption></figure>'
    '<figure><figcaption><span class="caption-number">Figure C.4 </span>the companion\'s own</figcaption></figure>'
    '<table><caption>Table C.2: the companion\'s own table</caption><tr><td>1</td></tr></table>',
    math=True,
)

#: One page per defect class: (file name, html, kind the check must report, text the message must contain).
SEEDED = [
    ("mathjax.html", page('<span class="math notranslate nohighlight">\\(\\sqrt{2}}\\)</span>', math=True), "mathjax", "MathJax error"),
    ("math_bel.html", page('<span class="math notranslate nohighlight">\\(2/\\sqrt 2 \x07pprox 1.41\\)</span>', math=True),
     "mathjax", "MathJax error"),
    ("image.html", page('<img src="missing.png" alt="gone">'), "image", "missing.png"),
    ("remote_image.html", page('<img src="https://example.org/logo.png" alt="remote">'), "network", "https://example.org/logo.png"),
    ("remote_script.html", page('<script src="https://cdn.example.org/mathjax.js"></script>'), "network", "cdn.example.org"),
    ("console.html", page('<script>console.error("boom from the page")</script>'), "console", "boom from the page"),
    ("exception.html", page('<script>null.property</script>'), "console", "uncaught exception"),
    ("control.html", page("<p>a BEL \x07 in the text</p>"), "control", "U+0007"),
    ("overflow.html", page('<div style="width:3000px">a wide block</div>'), "overflow", "wider than the"),
    ("cut_off.html", page('<div style="overflow:hidden; width:400px"><table style="width:900px"><tr><td>cut</td></tr></table></div>'),
     "overflow", "cut off"),
    ("numbering.html", page('<figure><figcaption><span class="caption-number">Fig. 18 </span>Table 3 regenerated</figcaption></figure>'),
     "numbering", '"Fig. 18"'),
    ("wrong_number.html", page('<figure class="memoir-figure-23"><figcaption><span class="caption-number">Figure 24 </span>'
                               'Figure 23 regenerated</figcaption></figure>'), "numbering", "memoir's figure 23"),
    ("companion_number.html", page('<figure><figcaption><span class="caption-number">Figure C.7 </span>'
                                   'Table 3 regenerated, in the memoir\'s layout</figcaption></figure>'), "numbering", "Table 3"),
    ("warning_output.html", page('<div class="cell_output"><div class="output stderr"><pre>/home/me/kincal/particle.py:288: '
                                 'ParticleCollapseWarning: particle cloud collapsed</pre></div></div>'), "output", "local path"),
    ("wide_table.html", page('<div style="overflow-x:auto"><table style="width:3000px"><tr><td>wide, in a scroll box</td></tr>'
                             '</table></div>'), "table", "wider than the"),
    ("nan_cells.html", page('<table><tr><th>mean [mm]</th></tr><tr><td>NaN</td></tr><tr><td>None</td></tr></table>'),
     "table", 'read "NaN"'),
    ("bare_index.html", page('<table><thead><tr><th></th><th>model</th></tr></thead><tbody><tr><th>0</th><td>a</td></tr>'
                             '<tr><th>1</th><td>b</td></tr><tr><th>2</th><td>c</td></tr></tbody></table>'), "table", "bare 0..2 index"),
    ("raw_dict.html", page('<div class="cell_output"><div class="output text_plain"><pre>{\'ekf\': \'0.61 s\', \'lm\': \'0.02 s\'}'
                           '</pre></div></div>'), "output", "raw dict or list"),
    ("raw_list.html", page('<div class="cell_output"><div class="output text_plain"><pre>[\'d2 - d3\']</pre></div></div>'),
     "output", "raw dict or list"),
    ("equation_number.html", page('<div class="math"><span class="eqno">(12)</span>\\[x\\]</div>', math=True), "numbering", "equation numbered (12)"),
]


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    site = tmp_path_factory.mktemp("site")
    mathjax = _mathjax_dir()
    if mathjax is None:
        pytest.fail("local MathJax (django-static-mathjax, in the test and book extras) is not installed")
    shutil.copytree(mathjax, site / "_static" / "_mathjax", ignore=shutil.ignore_patterns("*.map"))
    (site / "pixel.png").write_bytes(PIXEL)
    (site / "index.html").write_text(CLEAN, encoding="utf-8")
    for name, html, _, _ in SEEDED:
        (site / name).write_text(html, encoding="utf-8")
    shots = tmp_path_factory.mktemp("shots")
    found = browser_check.run(site, screenshots=shots, width=1000, height=700)
    return {r.page: r for r in found}, shots


def test_a_clean_page_passes(reports):
    by_page, shots = reports
    assert by_page["index.html"].problems == {}
    assert (shots / "index.png").stat().st_size > 1000  # a real screenshot


@pytest.mark.parametrize(("name", "kind", "text"), [(n, k, t) for n, _, k, t in SEEDED], ids=[n for n, *_ in SEEDED])
def test_each_seeded_defect_fails(reports, name, kind, text):
    report = reports[0][name]
    assert kind in report.problems, f"{name}: expected a {kind!r} problem, got {report.problems}"
    assert any(text in message for message in report.problems[kind]), report.problems[kind]


def test_seeded_pages_have_no_unrelated_problems(reports):
    # Each seeded page fails for its own defect (the BEL page also for its control character; a missing
    # or blocked image is also a failed load in the console), so a check that fires everywhere is caught.
    allowed = {"math_bel.html": {"mathjax", "control"}, "remote_image.html": {"network", "image", "console"},
               "remote_script.html": {"network", "console"}, "image.html": {"image", "console"}}
    for name, _, kind, _ in SEEDED:
        assert set(reports[0][name].problems) <= allowed.get(name, {kind}), (name, reports[0][name].problems)


def test_a_memoir_number_captioned_on_two_pages_is_reported_on_the_second(tmp_path):
    figure = ('<figure class="memoir-figure-23"><figcaption><span class="caption-number">Figure 23 </span>'
              'Regenerated</figcaption></figure>')
    counterpart = ('<figure class="companion-figure"><figcaption><span class="caption-number">Figure C.3 </span>'
                   "The counterpart of the memoir's Figure 23</figcaption></figure>")
    for name, body in (("a.html", figure), ("b.html", figure), ("c.html", counterpart)):
        (tmp_path / name).write_text(page(body), encoding="utf-8")
    found = {r.page: r for r in browser_check.run(tmp_path, screenshots=None, width=1000, height=700)}
    assert "numbering" not in found["a.html"].problems and "numbering" not in found["c.html"].problems
    assert any("figure 23 is captioned 2 times" in m for m in found["b.html"].problems["numbering"])


def test_the_command_line_exits_1_on_a_defect_and_saves_screenshots(tmp_path):
    site = tmp_path / "run" / "book" / "_build" / "html"
    site.mkdir(parents=True)
    (site / "index.html").write_text(page("<p>fine</p>"), encoding="utf-8")
    (site / "bad.html").write_text(page('<img src="missing.png" alt="gone">'), encoding="utf-8")
    assert browser_check.main([str(site)]) == 1
    shots = tmp_path / "run" / "browser-check"
    assert sorted(p.name for p in shots.glob("*.png")) == ["bad.png", "index.png"]
    assert (shots / "report.json").exists()
    (site / "bad.html").unlink()
    assert browser_check.main([str(site)]) == 0


def test_the_command_line_exits_2_without_a_book(tmp_path, capsys):
    assert browser_check.main([str(tmp_path)]) == 2
    assert "not a built book" in capsys.readouterr().err
