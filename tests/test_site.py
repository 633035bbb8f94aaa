"""The results page (`vgpa report --html`, issue 21): a static site under the report folder
whose every picture and link is a file there, whose Table I is `table1.csv`, and which a
real browser (headless Chromium, when installed) opens with nothing broken."""

from __future__ import annotations

import html as html_text
import json
import os
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

import pandas as pd
import pytest
from PIL import Image
from typer.testing import CliRunner

from tests.conftest import THREE, copy_scenes, hand_eval
from vgpa_cli.cli.app import app
from vgpa_cli.db import Store
from vgpa_cli.reports.site import KEY_ATTRS
from vgpa_cli.scenarios.io import load_suite


def _eval(store, method, folder, oks, perception="camera", shift=None, run_id=None):
    """A finished evaluation of the suite in `folder` (`hand_eval`)."""
    return hand_eval(store, method, load_suite(folder), shift, oks, perception, run_id,
                     suite=folder)


def _run(store, method, seed, status="FINISHED", epochs=3, name=None):
    rid = store.create_run(name or f"{method}-smoke-s{seed}-20260101T000000", method, "smoke",
                           {"epochs": epochs}, seed, f"runs/{method}-s{seed}")
    for e in range(1, epochs + 1):
        store.add_epoch(rid, epoch=e, high_success=0.1 * e, low_success=0.2 * e)
    store.heartbeat(rid, epochs_done=epochs, episodes_done=10 * epochs, env_steps=100 * epochs)
    store.set_status(rid, status)
    return rid


def _image(path: Path, frames: int = 1) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    imgs = [Image.new("RGB", (32, 24), (40 * k, 120, 200)) for k in range(frames)]
    imgs[0].save(path, save_all=frames > 1, append_images=imgs[1:])


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """A small database written as `make demo` writes its own: baselines, the privileged
    oracle, a shifted evaluation, trained runs (one evaluated and rendered, one still
    running), scene renders and episode GIFs; then `vgpa report --html`."""
    root = tmp_path_factory.mktemp("site")
    scen = copy_scenes(root / "scenarios" / "test", THREE)
    (root / "scenarios" / "manifest.json").write_text(json.dumps(
        {"test": {lvl: {"drawn": 21, "rejected": 1} for lvl in ("slight", "moderate",
                                                                 "dense")}}))
    url = f"sqlite:///{root / 'vgpa.db'}"
    store = Store(url)
    _eval(store, "direct", scen, (1, 0, 1), perception="state")
    _eval(store, "direct", scen, (1, 0, 0))
    _eval(store, "direct", scen, (0, 0, 0), shift="camera-pose")
    _eval(store, "scripted-push", scen, (1, 1, 0))
    _eval(store, "oracle", scen, (1, 1, 1))
    vgpa = _run(store, "vgpa", 0)
    _eval(store, "vgpa", scen, (1, 0, 0), run_id=vgpa)
    hac = _run(store, "hac", 0)
    _eval(store, "hac", scen, (0, 0, 0), run_id=hac)
    _run(store, "vgpa", 1, status="RUNNING", epochs=0)
    out = root / "reports"
    _image(out / "scenes" / f"{THREE[2]}.png")
    _image(out / "episodes" / f"run{vgpa}-vgpa-{THREE[2]}-t0.gif", frames=2)
    _image(out / "episodes" / f"scripted-push-{THREE[2]}-t0.gif", frames=2)
    # the committed record beside it: real runs (12 epochs, two seeds of VGPA, one of HAC)
    record = f"sqlite:///{root / 'record.db'}"
    kept = Store(record)
    for method, seed in (("vgpa", 0), ("vgpa", 1), ("hac", 0)):
        rid = _run(kept, method, seed, epochs=12)
        _eval(kept, method, scen, (1, 1, seed) if method == "vgpa" else (0, 0, 0),
              run_id=rid)
    _eval(kept, "direct", scen, (1, 1, 0))
    _eval(kept, "direct", scen, (1, 1, 0), perception="state")
    r = CliRunner().invoke(app, ["report", "--db", url, "--out", str(out), "--html",
                                 "--record", record])
    assert r.exit_code == 0, r.output
    return {"out": out, "output": r.output, "runs": (vgpa, hac, vgpa + 2), "url": url,
            "record": record}


class _Page(HTMLParser):
    """Every element's attributes, and Table I's rows (their data-* attributes)."""

    def __init__(self):
        super().__init__()
        self.elements: list[tuple[str, dict]] = []
        self.table1_rows: list[dict] = []
        self._in_table1 = False
        self.body: dict = {}

    def handle_starttag(self, tag, attrs):
        a = {k: v or "" for k, v in attrs}
        self.elements.append((tag, a))
        if tag == "table":
            self._in_table1 = "table1" in a.get("class", "").split()
        elif tag == "tr" and self._in_table1 and "data-level" in a:
            self.table1_rows.append({k[5:].replace("-", "_"): v for k, v in a.items()
                                     if k.startswith("data-")})
        elif tag == "body":
            self.body = a

    def handle_endtag(self, tag):
        if tag == "table":
            self._in_table1 = False


def _parse(html: str) -> _Page:
    p = _Page()
    p.feed(html)
    return p


def _check_links(page: _Page, where: Path) -> int:
    """Every img src and a href is a relative file that exists; no http(s) resource
    anywhere. Returns how many were checked."""
    n = 0
    for tag, attrs in page.elements:
        for name, value in attrs.items():
            assert not value.lower().startswith(("http://", "https://", "//")), (tag, value)
            if name == "style":
                assert "url(" not in value, value
        assert tag not in ("link", "iframe") and not (tag == "script" and attrs.get("src"))
        ref = attrs.get("src") if tag == "img" else attrs.get("href") if tag == "a" else None
        if ref is None or ref.startswith("#"):
            continue
        u = urlparse(ref)
        assert not u.scheme and not u.netloc, ref
        target = (where.parent / unquote(u.path)).resolve()
        assert target.is_file(), f"{where.name}: {tag} {ref} -> {target} is not a file"
        n += 1
    return n


def _csv_rows(out: Path) -> list[dict]:
    t = pd.read_csv(out / "table1.csv", dtype=str, keep_default_na=False)
    return t[KEY_ATTRS].to_dict("records")


def test_report_html_writes_the_page_and_prints_its_path_last(site):
    index = site["out"] / "index.html"
    assert index.is_file()
    assert site["output"].strip().splitlines()[-1] == f"results page: {index.resolve()}"


def test_every_picture_and_link_of_every_page_is_a_file_under_the_folder(site):
    out = site["out"]
    pages = sorted(out.rglob("*.html"))
    names = {p.relative_to(out).as_posix() for p in pages}
    vgpa, hac, running = site["runs"]
    assert {"index.html", f"pages/run-{vgpa}.html", f"pages/run-{hac}.html",
            f"pages/run-{running}.html"} <= names
    assert any(n.startswith("pages/suite-") for n in names)
    for p in pages:
        page = _parse(p.read_text(encoding="utf-8"))
        assert _check_links(page, p) > 0
        for f in Path(out).rglob("*"):
            assert f.resolve().is_relative_to(out.resolve())


def test_table1_rows_are_table1_csv(site):
    page = _parse((site["out"] / "index.html").read_text(encoding="utf-8"))
    rows = _csv_rows(site["out"])
    # 7 keys (direct state, camera and under camera-pose, scripted push, oracle, vgpa, hac)
    # × the 3 levels and `all`
    assert len(rows) == 7 * 4
    assert page.table1_rows == rows


def test_the_page_holds_what_the_report_wrote(site):
    out = site["out"]
    html = (out / "index.html").read_text(encoding="utf-8")
    for part in ('src="fig2_vgpa_vs_hac.png"', 'src="fig3_ablation.png"',
                 'src="robustness.png"', "Claims of the paper", "camera-pose",
                 'src="episodes/scripted-push-', 'href="table1.csv"'):
        assert part in html, part
    assert "oracle (privileged)" in html and 'class="privileged"' in html
    vgpa, _, running = site["runs"]
    run = html_text.unescape((out / "pages" / f"run-{vgpa}.html").read_text(encoding="utf-8"))
    for part in (f'src="../curves/run-{vgpa}-vgpa-smoke-s0-20260101T000000.png"',
                 f'src="../episodes/run{vgpa}-vgpa-', '"epochs": 3', "differ from the default",
                 "33.3"):  # its evaluation: 1 of 3 trials
        assert part in run, part
    assert "None rendered" in (out / "pages" / f"run-{running}.html").read_text()
    suite = next((out / "pages").glob("suite-*.html")).read_text(encoding="utf-8")
    for part in (f'src="../scenes/{THREE[2]}.png"', "manifest.json", "<td class=\"num\">21</td>",
                 "3/3"):  # every committed scene is certified at its 3 trial starts
        assert part in suite, part


def test_the_page_shows_the_committed_record_first_and_labelled(site):
    """With --record the page opens with the committed record — its headline table, Table
    I, Fig. 2 of its runs (12 epochs, not the demo's 3), its claims — and says what was run
    here apart; every file of it under OUT/record/."""
    out = site["out"]
    html = html_text.unescape((out / "index.html").read_text(encoding="utf-8"))
    assert html.index('id="record"') < html.index('id="table1"')
    assert "The committed record: sqlite:///" in html and "what was run here" in html
    assert 'src="record/fig2_vgpa_vs_hac.png"' in html and 'class="table1-record"' in html
    assert "Where it stands (the README's table)" in html and "| vgpa |" not in html
    curve = pd.read_csv(out / "record" / "comparison_curves.csv")
    assert curve[curve["method"] == "vgpa"]["epoch"].max() == 12
    claims = (out / "record" / "comparison.md").read_text().split("## Claims")[1]
    verdicts = [line for line in claims.splitlines() if line.startswith("- ")]
    assert any(v in line for line in verdicts for v in (": holds", ": contradicted",
                                                       ": undecided"))
    assert any(line.startswith("- VGPA final high-level success") for line in verdicts)
    assert any(line.startswith("- Occlusion costs direct picking") for line in verdicts)
    r = CliRunner().invoke(app, ["report", "--db", site["url"], "--out", str(out / "x"),
                                 "--record", site["record"]])
    assert r.exit_code == 2 and "give --html too" in r.output


def test_report_html_on_a_database_without_runs_or_shifts(tmp_path):
    """Evaluations only: the page says there are no runs and no comparison, no robustness."""
    url = f"sqlite:///{tmp_path / 'r.db'}"
    _eval(Store(url), "direct", copy_scenes(tmp_path / "s", THREE), (1, 0, 1))
    out = tmp_path / "rep"
    r = CliRunner().invoke(app, ["report", "--db", url, "--out", str(out), "--html"])
    assert r.exit_code == 0, r.output
    html = (out / "index.html").read_text(encoding="utf-8")
    assert "No training runs in the database" in html and 'id="robustness"' not in html
    for p in out.rglob("*.html"):
        _check_links(_parse(p.read_text(encoding="utf-8")), p)
    assert _parse(html).table1_rows == _csv_rows(out)


# ---------------------------------------------------------------------------- a real browser
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="headless Chromium is not installed (Debian: apt-get install "
    "chromium; .ci/run installs it): the page was checked above without a browser")


def _chromium(tmp_path: Path, page: Path, *args: str) -> str:
    """Run headless Chromium on `page` with the flags this closed machine needs (no
    background networking: its connections would be refused)."""
    profile = tmp_path / f"chromium-profile-{len(list(tmp_path.glob('chromium-profile-*')))}"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", "--disable-extensions", "--hide-scrollbars",
           f"--user-data-dir={profile}", "--virtual-time-budget=5000", *args,
           page.resolve().as_uri()]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


@needs_chromium
def test_chromium_opens_the_page_with_nothing_broken(site, tmp_path):
    out = site["out"]
    index = out / "index.html"
    dom = _parse(_chromium(tmp_path, index, "--dump-dom"))
    assert dom.body.get("data-broken-images") == "0", dom.body  # every picture decoded
    assert _check_links(dom, index) > 10
    assert dom.table1_rows == _csv_rows(out)
    vgpa = site["runs"][0]
    run = out / "pages" / f"run-{vgpa}.html"
    run_dom = _parse(_chromium(tmp_path, run, "--dump-dom"))
    assert run_dom.body.get("data-broken-images") == "0"
    _check_links(run_dom, run)


@needs_chromium
def test_table1_fits_a_1280_px_window(site, tmp_path):
    """At 1280 px neither Table I (with its shift and world columns) nor the record's
    scrolls sideways: the page's own script counts the tables wider than their box."""
    dom = _parse(_chromium(tmp_path, site["out"] / "index.html", "--window-size=1280,1600",
                           "--dump-dom"))
    assert dom.body.get("data-wide-tables") == "0", dom.body


@needs_chromium
def test_chromium_screenshot_of_the_page_is_not_blank(site, tmp_path):
    shot = tmp_path / "index.png"
    _chromium(tmp_path, site["out"] / "index.html", f"--screenshot={shot}",
              "--window-size=1280,1600")
    img = Image.open(shot).convert("L")
    assert img.size == (1280, 1600)
    lo, hi = img.getextrema()
    colours = len(Image.open(shot).convert("RGB").getcolors(maxcolors=1 << 20) or [])
    assert hi - lo > 100 and colours > 50, (lo, hi, colours)  # text, tables and figures


# ---------------------------------------------------------------------------- reads at a glance
@pytest.fixture(scope="module", autouse=True)
def shipped_ibrl():
    """The page's logic whatever the package ships: these tests read a shipped `vgpa-ibrl`
    (issue 25's seed 2), paired with the start it was fine-tuned from."""
    from vgpa_cli.reports import paired

    shipped = paired.Shipped("vgpa-ibrl", "vgpa-ibrl-default-s2-20261220T102739")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(paired, "shipped_policy", lambda path=None: shipped)
        yield shipped


@pytest.fixture(scope="module")
def glance(tmp_path_factory):
    """The shipped method (meta.json's run and its pretrained evaluations), the scripted
    push and two seeds of vgpa-dagger on three held-out scenes, one trial each; shifted
    (camera-pose) evaluations of the first two with and without the cup calibration."""
    from vgpa_cli.reports import paired
    from vgpa_cli.training.methods import resolve_settings

    root = tmp_path_factory.mktemp("glance")
    scen = copy_scenes(root / "scenarios" / "test", THREE)
    url = f"sqlite:///{root / 'g.db'}"
    store = Store(url)
    shipped = paired.shipped_policy()
    pretrained = f"{shipped.method}[pretrained]"
    run = _run(store, shipped.method, 2, name=shipped.run)  # known by its name, not its id
    ids = {"run state": _eval(store, shipped.method, scen, (1, 1, 0), "state", run_id=run),
           "run camera": _eval(store, shipped.method, scen, (1, 0, 0), run_id=run)}
    for calibrate, oks in (("none", (1, 1, 1)), ("cup", (1, 1, 1))):
        ids[f"pretrained {calibrate}"] = hand_eval(store, pretrained, load_suite(scen), None,
                                                   oks, calibrate=calibrate, suite=scen)
    for calibrate, oks in (("none", (0, 1, 0)), ("cup", (1, 1, 1))):
        hand_eval(store, pretrained, load_suite(scen), "camera-pose", oks, calibrate=calibrate,
                  suite=scen)
    ids["push state"] = _eval(store, "scripted-push", scen, (1, 0, 0), "state")
    for calibrate, plain, shifted in (("none", (1, 0, 1), (0, 0, 0)),
                                      ("cup", (1, 1, 0), (1, 0, 1))):
        ids[f"push {calibrate}"] = hand_eval(store, "scripted-push", load_suite(scen), None,
                                             plain, calibrate=calibrate, suite=scen)
        hand_eval(store, "scripted-push", load_suite(scen), "camera-pose", shifted,
                  calibrate=calibrate, suite=scen)
    chain = resolve_settings("vgpa-dagger", "default").world.to_dict()
    for seed, oks in ((1, (0, 1, 1)), (0, (1, 0, 0))):  # seed 1 first: shown by seed
        rid = _run(store, "vgpa-dagger", seed)
        ids[f"dagger {seed}"] = hand_eval(store, "vgpa-dagger", load_suite(scen), None, oks,
                                          "state", rid, suite=scen, world_config=chain)
    out = root / "reports"
    r = CliRunner().invoke(app, ["report", "--db", url, "--out", str(out), "--html"])
    assert r.exit_code == 0, r.output
    return {"out": out, "store": store, "ids": ids, "pretrained": pretrained,
            "html": html_text.unescape((out / "index.html").read_text(encoding="utf-8"))}


def test_the_unshifted_rows_come_before_any_shifted_row(glance):
    """Table I's headline rows first, then the comparisons and the pivot, the shifted rows
    last; the same order in table1.csv and table1.md."""
    html = glance["html"]
    page = _parse(html)
    shifts = [r["shift"] for r in page.table1_rows]
    assert shifts == sorted(shifts, key=bool) and "" in shifts and "camera-pose" in shifts
    assert page.table1_rows == _csv_rows(glance["out"])
    first_shifted = html.index('data-shift="camera-pose"')
    assert html.index('id="table1"') < html.rindex('data-shift=""') < html.index('id="paired"')
    assert html.index('id="paired"') < html.index('id="robustness"') < html.index(
        'id="shifted"') < first_shifted
    md = (glance["out"] / "table1.md").read_text()
    headings = [line for line in md.splitlines() if line.startswith("## ")]
    assert len(headings) == 2 and headings[1] == headings[0] + " — under domain shifts"
    shifted = md.index(headings[1])
    assert "| camera-pose |" not in md[:shifted] and "| camera-pose |" in md[shifted:]


def test_the_robustness_pivot_is_method_by_shift_with_both_calibrations(glance):
    """A row per method with shifted evaluations, a column pair per shift (the unshifted
    first): no calibration and the cup's, each drop from its own calibration's unshifted."""
    from vgpa_cli.reports.robustness import pivot, pivot_markdown, robustness_table

    p = pivot(robustness_table(glance["store"].trials_frame()))
    assert p.shifts == ("none", "camera-pose") and p.calibrations == ("none", "cup")
    assert [label for label, _, _ in p.rows] == ["scripted-push", glance["pretrained"]]
    push = p.rows[0][2]
    assert push[("none", "none")][0] == pytest.approx(2 / 3)
    assert push[("camera-pose", "none")] == (0.0, pytest.approx(200 / 3))
    assert push[("camera-pose", "cup")] == (pytest.approx(2 / 3), pytest.approx(0))
    md = pivot_markdown(p)
    assert ("| method | no shift, no cal. | no shift, cup cal. | camera-pose, no cal. | "
            "camera-pose, cup cal. |") in md
    assert "| scripted-push | 66.7 | 66.7 | 0.0 (+66.7) | 66.7 (+0.0) |" in md
    # the page: two header rows (a shift spans its calibrations), four cells a method
    table = glance["html"].split('<table class="pivot">')[1].split("</table>")[0]
    head, body = table.split("</thead>")
    assert head.count('colspan="2"') == 2 and head.count("cup calibration") == 2
    assert body.count("<tr") == 2 and body.count('<td class="num') == 2 * 4
    assert "0.0<br>" in body and "(+66.7)" in body


def test_the_shipped_method_is_paired_with_the_dagger_start_and_the_scripted_push(glance):
    """Per protocol of the shipped side (its pretrained evaluation over its run's): against
    each seed of vgpa-dagger, in order, and the scripted push; a line where there is none."""
    from vgpa_cli.reports.paired import paired_comparisons

    store, ids = glance["store"], glance["ids"]
    got = paired_comparisons(store.trials_frame(), store.list_runs())
    shown = [(p.against, p.protocol, p.evaluations if p.comparison else p.note.split(":")[0])
             for p in got]
    none = "no vgpa-dagger evaluation with this perception, detector and calibration"
    state = "state, no calibration"
    camera = "camera (color detector), {} calibration"
    assert shown == [
        ("vgpa-dagger", state, (ids["run state"], ids["dagger 0"])),
        ("vgpa-dagger", state, (ids["run state"], ids["dagger 1"])),
        ("vgpa-dagger", camera.format("no"), none),
        ("vgpa-dagger", camera.format("cup"), none),
        ("scripted-push", state, (ids["run state"], ids["push state"])),
        ("scripted-push", camera.format("no"), (ids["pretrained none"], ids["push none"])),
        ("scripted-push", camera.format("cup"), (ids["pretrained cup"], ids["push cup"]))]
    c = got[5].comparison  # (1, 1, 1) against (1, 0, 1): the moderate scene, A's only
    assert c.labels == (glance["pretrained"], "scripted-push")
    r = c.overall
    assert (r.trials, r.a_wins, r.b_wins, r.mcnemar_p) == (3, 1, 0, 1.0)
    assert r.difference == pytest.approx(1 / 3) and r.verdict == "no difference"
    assert got[1].comparison.labels[1] == "vgpa-dagger run {}, seed 1".format(
        store.get_evaluation(ids["dagger 1"]).run_id)
    html = glance["html"]
    section = html[html.index('id="paired"'):html.index('id="robustness"')]
    assert section.count('<div class="paired" data-against="vgpa-dagger">') == 2
    assert section.count('<div class="paired" data-against="scripted-push">') == 3
    assert section.count('class="missing" data-against="vgpa-dagger"') == 2
    assert "+33.3" in section and "no difference: " in section
    assert (glance["out"] / "paired.md").read_text().count("| all | 3 | 3 |") == 5


def test_no_counterpart_in_the_database_is_a_line_not_a_table(tmp_path):
    from vgpa_cli.reports import paired
    from vgpa_cli.reports.paired import paired_comparisons, to_markdown

    store = Store(f"sqlite:///{tmp_path / 'n.db'}")
    scen = copy_scenes(tmp_path / "s", THREE)
    _eval(store, f"{paired.shipped_policy().method}[pretrained]", scen, (1, 1, 0))
    got = paired_comparisons(store.trials_frame(), store.list_runs())
    assert [(p.against, p.comparison) for p in got] == [("vgpa-dagger", None),
                                                       ("scripted-push", None)]
    md = to_markdown(got)
    assert "no unshifted vgpa-dagger evaluation of this suite in the database" in md
    assert "|" not in md
