"""The documentation a newcomer relies on: a short README whose Quick start is the two make targets,
generated references that match the code, and links that lead somewhere."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)


def _gen():
    spec = importlib.util.spec_from_file_location("gen_reference", ROOT / "scripts" / "gen_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _pages() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lowercase, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = FENCE.sub("", page.read_text())
    return {_slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.*?)\s*#*$", text, re.M)}


def test_readme_is_short_and_quick_start_is_the_two_make_targets():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 300, "README.md is for a newcomer: at most 300 lines"
    quick = text.split("\n## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"^```\w*\n(.*?)^```", quick, re.S | re.M)
    assert len(blocks) == 1, "the Quick start has one command block"
    assert [ln.strip() for ln in blocks[0].strip().splitlines()] == ["make demo", "make test"]


@pytest.mark.parametrize("page", ["cli", "config"])
def test_generated_reference_matches_the_code(page):
    gen = _gen()
    path = DOCS / "reference" / f"{page}.md"
    fresh = {"cli": gen.cli_markdown, "config": gen.config_markdown}[page]()
    assert path.read_text() == fresh, f"{path.relative_to(ROOT)} is stale: run python scripts/gen_reference.py"


def test_cli_reference_does_not_depend_on_the_terminal_width(monkeypatch):
    gen = _gen()
    wide = gen.cli_markdown()
    monkeypatch.setenv("COLUMNS", "40")
    assert gen.cli_markdown() == wide


def test_every_sub_command_is_in_the_cli_reference():
    gen = _gen()
    text = (DOCS / "reference" / "cli.md").read_text()
    commands = [path for path, _parser, _help in gen.all_commands()]
    assert {"run", "fit friction", "demo"} <= set(commands)
    for path in commands:
        assert re.search(rf"^## epsrig {re.escape(path)}$", text, re.M), f"`epsrig {path}` missing"


def test_every_config_section_is_in_the_config_reference():
    from estimator.params import EpsParams
    from procedures import PROCEDURES
    from rig.config import RigConfig

    text = (DOCS / "reference" / "config.md").read_text()
    for model in (RigConfig, EpsParams):
        for name in model.model_fields:
            if name != "sim":  # the [sim] tables have their own section
                assert re.search(rf"`{name}`|`\[\[?{name}\b", text), f"{model.__name__}.{name} missing"
    for name, proc in PROCEDURES.items():
        section = text.split(f"\n### {name}\n", 1)[1].split("\n### ", 1)[0]
        for field in proc.Params.model_fields:
            assert f"| `{field}` |" in section, f"procedure {name}: parameter {field} missing"


def test_relative_links_point_to_existing_files_and_headings():
    broken = []
    for page in _pages():
        text = FENCE.sub("", page.read_text())
        for target in LINK.findall(text):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
                continue
            file_part, _, anchor = target.partition("#")
            dest = (page.parent / file_part).resolve() if file_part else page
            where = f"{page.relative_to(ROOT)} -> {target}"
            if not dest.exists():
                broken.append(f"{where}: no such file")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                broken.append(f"{where}: no such heading")
    assert not broken, "\n".join(broken)


def test_hand_written_docs_tell_no_history_and_stay_inside_the_repo():
    """Generated text (the two references, the benchmark table) mirrors the code and is left out."""
    from benchmarks.__main__ import BEGIN, END

    generated = {DOCS / "reference" / "cli.md", DOCS / "reference" / "config.md"}
    pattern = re.compile(r"\bissue \d|\bdev [A-G]\b|\bInterface \d|\bthis round\b|\.\./shared")
    found = []
    for page in _pages():
        if page in generated:
            continue
        text = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), "", page.read_text(), flags=re.S)
        found += [f"{page.relative_to(ROOT)}: {m.group(0)!r}" for m in pattern.finditer(text)]
    assert not found, "\n".join(found)


def test_bench_write_docs_replaces_rows_between_the_markers():
    from benchmarks.__main__ import BEGIN, END, update_page

    page = f"intro\n{BEGIN}\n| benchmark | value |\n|---|---|\n| `a` | 1 | s | p | 2 | old |\n" \
           f"| `b` | 3 | s | p | 4 | old |\n{END}\noutro\n"
    out = update_page(page, {"b": {"value": 5.0, "unit": "s", "peer": "x|y", "ratio": 0.5}}, "today")
    assert out.startswith("intro\n") and out.endswith(f"{END}\noutro\n")
    assert "| `a` | 1 | s | p | 2 | old |" in out, "rows of benchmarks not run are kept"
    assert "| `b` | 5 | s | x/y | 0.5 | today |" in out and "| `b` | 3 |" not in out
    with pytest.raises(ValueError):
        update_page("no markers", {}, "today")
    perf = (DOCS / "reference" / "performance.md").read_text()
    assert BEGIN in perf and END in perf
