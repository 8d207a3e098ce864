"""The HTML reports of fit, compare and diagnose are one kind of page: a single file that works
offline (every image inline), opens with the verdict and the before/after table, and fits a laptop
screen (page width bounded, images scaled to it, wide tables scrolling in their own box)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from epsrig.cli import main
from epsrig.config import config_path

sys.path.insert(0, str(Path(__file__).parent))
from test_no_internal_errors import _preload_log  # noqa: E402

EPS = str(config_path("eps.toml"))


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    d = tmp_path_factory.mktemp("reports")
    log = d / "preload.mcap"
    log.write_bytes(_preload_log())
    runs = {
        "fit": ["fit", "friction", str(log), "--report", str(d / "fit")],
        "compare": ["compare", str(log), "--params", EPS, "--params", EPS, "--report", str(d / "compare")],
        "diagnose": ["diagnose", str(log), "--params", EPS, "--report", str(d / "diagnose")],
    }
    out = {}
    for name, argv in runs.items():
        assert main(argv + ["--json"]) == 0, name
        out[name] = (d / name / "report.html").read_text(encoding="utf-8")
    return out


@pytest.mark.parametrize("name", ["fit", "compare", "diagnose"])
def test_one_self_contained_page(pages, name):
    page = pages[name]
    assert page.count("<html") == 1 and page.lower().startswith("<!doctype html>")
    srcs = re.findall(r"""(?:src|href)=['"]([^'"]+)""", page)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)  # nothing outside the file
    assert "max-width:1280px" in page and "img{max-width:100%" in page  # 1366 px screen, images scaled
    assert "<table" not in page.replace("<div class='scroll'><table", "")  # every table scrolls in its box


@pytest.mark.parametrize("name,first_table", [("fit", "Parameters (eq. 3)"), ("compare", "Before / after"),
                                              ("diagnose", "error reduction")])
def test_the_page_opens_with_the_verdict_then_the_table(pages, name, first_table):
    page = pages[name]
    body = page[page.index("<body>"):]
    v, t, img = body.index("class='verdict'"), body.index(first_table), body.index("<img")
    assert v < t < img
    assert body.index("<table") > v
