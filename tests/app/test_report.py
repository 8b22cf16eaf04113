"""rwhe calibrate --report: one self-contained HTML page, a PNG per figure it lists."""

import base64
import json
import sys
from html.parser import HTMLParser

import pytest
from conftest import SAMPLE, error_line, run_cli


class _Page(HTMLParser):
    """Every tag's attributes, the figures listed in the contents and each figure's img."""

    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.listed: list[str] = []
        self.images: dict[str, list[str]] = {}
        self._figure = None
        self._in_nav = False

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append((tag, attrs))
        if tag == "nav":
            self._in_nav = True
        elif tag == "a" and self._in_nav:
            self.listed.append(attrs["href"].lstrip("#"))
        elif tag == "figure":
            self._figure = attrs["id"]
            self.images[self._figure] = []
        elif tag == "img" and self._figure is not None:
            self.images[self._figure].append(attrs["src"])

    def handle_endtag(self, tag):
        if tag == "nav":
            self._in_nav = False
        elif tag == "figure":
            self._figure = None


def _page(path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def _self_contained(page: _Page) -> None:
    for tag, attrs in page.tags:
        assert tag not in ("script", "link", "iframe"), tag
        for key in ("src", "href"):
            if key not in attrs:
                continue
            value = attrs[key]
            assert not value.startswith(("http://", "https://", "//")), (tag, value)
            if key == "src":
                assert value.startswith("data:image/png;base64,"), value[:40]
            if key == "href":
                assert value.startswith("#"), value


def test_report_of_the_sample(tmp_path):
    report, result = tmp_path / "report.html", tmp_path / "result.json"
    code, out, err = run_cli("calibrate", SAMPLE, "--report", report, "-o", result)
    assert code == 0, err
    assert f"wrote {report}" in out
    page = _page(report)
    _self_contained(page)
    assert page.listed == ["fig-rms-per-stop", "fig-robot-corrections", "fig-histogram-0",
                           "fig-coverage-0", "fig-histogram-1", "fig-coverage-1"]
    for figure in page.listed:
        assert len(page.images[figure]) == 1, figure
        png = base64.b64decode(page.images[figure][0].split(",", 1)[1])
        assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 1000
    text = report.read_text()
    doc = json.loads(result.read_text())
    for section in ('id="result"', 'id="metrics"', 'id="outliers"', 'id="selection"',
                    'id="systematic"', "world_T_base (X)", "camera_T_hand (Z) camera1",
                    "1-sigma", "held-out RMS per camera"):
        assert section in text, section
    assert doc["method"] in text and doc["selection"]["reason"].split("(")[0].strip() in text


def test_report_of_poses_alone_has_no_image_figures(tmp_path):
    code, _, err = run_cli("simulate", "shah", tmp_path / "shah", "--eta", "0.02", "--seed", "2")
    assert code == 0, err
    report = tmp_path / "r.html"
    code, _, err = run_cli("calibrate", tmp_path / "shah", "--method", "c2", "--report", report,
                           "-q")
    assert code == 0, err
    page = _page(report)
    _self_contained(page)
    assert page.listed == [] and "No corners" in report.read_text()


def test_report_without_matplotlib_is_one_error_before_any_work(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib fails
    code, _, err = run_cli("calibrate", SAMPLE, "--report", tmp_path / "r.html", "-o",
                           tmp_path / "r.json")
    error_line(code, err, "matplotlib", "rwhe-graph[plots]")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("where", ["missing/r.html", "same"])
def test_report_path_is_planned_with_the_other_outputs(tmp_path, where):
    out = tmp_path / "r.json"
    report = out if where == "same" else tmp_path / where
    code, _, err = run_cli("calibrate", SAMPLE, "--method", "c2", "-o", out, "--report", report)
    error_line(code, err, "--report")
    assert not out.exists()
