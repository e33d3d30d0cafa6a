"""`spikeosc reproduce`: the report built by the real pipeline at tiny sizes, its JSON, its page, and
the page rendered in headless Chromium (every image loads, every table has rows; the screenshot
is kept under out/test-artifacts/ or $SPIKEOSC_TEST_ARTIFACTS)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

from spikeosc.cli import main
from spikeosc.experiments.report import PAPER_CLAIMS, STAGES, ReproduceConfig, reproduce
from spikeosc.experiments.report.html import fmt, render

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO.parent / "shared" / "reference" / "menon-task-space-spiking-control.txt"
CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None)


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    reproduce(out, ReproduceConfig.tiny())
    return out


class _Page(HTMLParser):
    """Collects the page's images, tables (row counts) and links."""

    def __init__(self):
        super().__init__()
        self.imgs: list[dict] = []
        self.tables: list[int] = []  # body rows per table
        self.videos: list[str] = []
        self.links: list[str] = []
        self._in_tbody = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a)
        elif tag == "table":
            self.tables.append(0)
        elif tag == "tbody":
            self._in_tbody = True
        elif tag == "tr" and self._in_tbody:
            self.tables[-1] += 1
        elif tag == "video":
            self.videos.append(a.get("src", ""))
        elif tag == "a" and "href" in a:
            self.links.append(a["href"])

    def handle_endtag(self, tag):
        if tag == "tbody":
            self._in_tbody = False


def _parse(text: str) -> _Page:
    p = _Page()
    p.feed(text)
    return p


def test_every_stage_ran_and_the_json_carries_the_page(report_dir):
    rep = json.loads((report_dir / "report.json").read_text())
    assert list(rep["sections"]) == list(STAGES)
    for name, sec in rep["sections"].items():
        assert sec["status"] == "ok", (name, sec.get("error"))
        assert sec["command"].startswith("spikeosc "), name
        for c in sec.get("comparisons", []):
            assert c["claim"] in PAPER_CLAIMS and c["cite"] == PAPER_CLAIMS[c["claim"]]["cite"]
    for key in ("machine", "seeds", "wall_s", "started_utc", "config"):
        assert key in rep
    assert rep["machine"]["versions"]["mujoco"]
    # The page is a pure function of the JSON: re-rendering the JSON gives the same page.
    assert render(rep) == (report_dir / "index.html").read_text()
    # Table I: the misprint in pool 4's Gamma_2 is flagged, every other entry matches.
    entries = rep["sections"]["factorization"]["results"]["table1_comparison"]
    bad = [(e["paper_pool"], e["output"]) for e in entries if not e["matches"]]
    assert bad == [(4, "tau2")]
    assert len(entries) == 10


def test_page_numbers_trace_to_the_json(report_dir):
    rep = json.loads((report_dir / "report.json").read_text())
    text = (report_dir / "index.html").read_text()
    # Every figure and video the page shows exists beside it, and every table has rows.
    page = _parse(text)
    files = [i["src"] for i in page.imgs] + page.videos
    assert len(page.imgs) >= 7
    for f in files:
        assert (report_dir / f).is_file(), f
    assert page.tables and all(n > 0 for n in page.tables)
    # Numbers: spot checks of the rule (value in JSON -> text on page).
    sweep = rep["sections"]["sweep"]
    for c in sweep["comparisons"]:
        if isinstance(c["ours"], list):
            assert fmt(c["ours"]) in text
    ana = next(r for r in sweep["results"]["summary"]["rows"] if r["controller"] == "analytical")
    assert f"{ana['rmse_pct']['median'][0]:.2f} [" in text
    assert fmt(rep["sections"]["draw"]["results"]["metrics"]["surface_peak_displacement_m"] * 100) in text


class _Text(HTMLParser):
    def __init__(self):
        super().__init__()
        self.chunks: list[str] = []
        self._skip = 0

    def handle_starttag(self, tag, attrs):
        self._skip += tag in ("style", "script")

    def handle_endtag(self, tag):
        self._skip -= tag in ("style", "script")

    def handle_data(self, data):
        if not self._skip:
            self.chunks.append(data)


NUMBER = re.compile(r"\d+(?:[.,]\d+)*(?:e[+-]?\d+)?")


def _leaves(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _leaves(v)
    elif isinstance(obj, list):
        yield obj
        for v in obj:
            yield from _leaves(v)
    else:
        yield obj


def test_every_number_on_the_page_is_in_the_json(report_dir):
    """Each number in the page's text is a number of report.json as the page formats it, or a
    number inside one of its strings."""
    rep = json.loads((report_dir / "index.html").with_name("report.json").read_text())
    specs = {""} | {f for sec in rep["sections"].values() for t in sec.get("tables", []) for f in t["formats"]}
    specs |= {".0f", ".1f", ".2f"}
    known = set()
    for v in _leaves(rep):
        texts = [v] if isinstance(v, str) else [fmt(v, s) for s in specs] if v is None or isinstance(
            v, (int, float, list)) else []
        for t in texts:
            known.update(NUMBER.findall(str(t)))
    p = _Text()
    p.feed((report_dir / "index.html").read_text())
    unknown = sorted(set(NUMBER.findall(" ".join(p.chunks))) - known)
    assert not unknown, f"numbers on the page that are not in report.json: {unknown[:20]}"


def test_paper_quotes_are_the_papers():
    if not PAPER.is_file():
        pytest.skip(f"the reference paper's text is not at {PAPER}")
    squash = lambda s: re.sub(r"\s+", "", s)  # noqa: E731
    raw = PAPER.read_text()
    for a, b in ((r"\times", "×"), (r"\pm", "±"), (r"^{\circ}", "°"), (r"\sim", "∼"), ("$", "")):
        raw = raw.replace(a, b)
    paper = squash(raw)
    for cid, c in PAPER_CLAIMS.items():
        for frag in c.get("verbatim", [c["quote"]]):
            assert squash(frag) in paper, (cid, frag)


def test_render_only_and_bad_dirs(report_dir, tmp_path, capsys):
    (report_dir / "index.html").unlink()
    assert main(["reproduce", "--render-only", "--out", str(report_dir)]) == 0
    assert (report_dir / "index.html").is_file()
    assert main(["reproduce", "--render-only", "--out", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert "no report at" in err and "Traceback" not in err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["reproduce", "--quick", "--out", str(blocker / "sub")]) == 2


def test_a_sweep_of_another_plan_is_not_mixed_in(report_dir):
    from spikeosc.experiments.report import ReportError

    from dataclasses import replace

    with pytest.raises(ReportError, match=r"other settings \(reaches 1 \(this run: 2\)\)"):
        reproduce(report_dir, replace(ReproduceConfig.tiny(), reaches=2))
    # nor a controller built with other neurons
    lif = ReproduceConfig.tiny()
    with pytest.raises(ReportError, match="other settings"):
        reproduce(report_dir, replace(lif, neural=replace(lif.neural, neuron="qif")))
    # the sweep's own files are judged by every setting too, without the report to go by
    report = report_dir / "report.json"
    saved = report.read_bytes()
    report.unlink()
    try:
        with pytest.raises(ReportError, match=r"sweep results made with other settings .*neuron 'lif'"):
            reproduce(report_dir, replace(lif, neural=replace(lif.neural, neuron="qif")))
    finally:
        report.write_bytes(saved)


def _chromium(args: list[str], profile: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
           f"--user-data-dir={profile}", "--virtual-time-budget=15000", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium is not installed (Debian: apt-get install chromium)")
def test_page_renders_in_headless_chromium(report_dir, tmp_path):
    url = (report_dir / "index.html").resolve().as_uri()
    dom = _chromium(["--dump-dom", url], tmp_path / "profile-dom")
    assert dom.returncode == 0, dom.stderr[-2000:]
    page = _parse(dom.stdout)
    assert len(page.imgs) >= 7
    broken = [i["src"] for i in page.imgs if not (i.get("data-loaded", "").isdigit() and int(i["data-loaded"]) > 0)]
    assert not broken, f"images that did not load in Chromium: {broken}"
    assert page.tables and all(n > 0 for n in page.tables), page.tables

    artifacts = Path(os.environ.get("SPIKEOSC_TEST_ARTIFACTS", REPO / "out" / "test-artifacts"))
    try:
        artifacts.mkdir(parents=True, exist_ok=True)
    except OSError:
        artifacts = tmp_path
    shot = artifacts / "report_screenshot.png"
    r = _chromium([f"--screenshot={shot}", "--window-size=1280,20000", url], tmp_path / "profile-shot")
    assert r.returncode == 0 and shot.is_file() and shot.stat().st_size > 10_000, r.stderr[-2000:]
    try:  # the window is taller than the page: crop the blank bottom (Pillow comes with matplotlib)
        from PIL import Image, ImageChops

        with Image.open(shot) as im:
            rgb = im.convert("RGB")
        box = ImageChops.difference(rgb, Image.new("RGB", rgb.size, (255, 255, 255))).getbbox()
        if box:
            rgb.crop((0, 0, rgb.size[0], min(rgb.size[1], box[3] + 20))).save(shot)
    except ImportError:
        pass
    print(f"screenshot of the report page: {shot}")
