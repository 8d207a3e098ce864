"""The tutorials and the README's worked example, followed literally as a newcomer would.

Each page's ```sh blocks run line by line through bash in a fresh empty folder, with the venv's
`epsrig` first on PATH (`scripts/run_docs.py`, which also rewrites the pages' outputs with
`--write`). Every command must succeed; every output block the page shows must be what the run
prints, text for text, each number within the tolerance the page states (numba and BLAS round the
last bits differently from machine to machine; the simulated rig is seeded, so the signals are the
same); and a block marked `expect=` (a verdict the prose promises) must hold. A page that drifts
from the code fails here with the line of the block and the figure that differs."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("run_docs", ROOT / "scripts" / "run_docs.py")
run_docs = importlib.util.module_from_spec(_spec)
sys.modules["run_docs"] = run_docs  # dataclasses look their module up while the module is executed
_spec.loader.exec_module(run_docs)


# a page is a whole workflow (the README's loop: six runs, four fits, two diagnoses): on a loaded
# 2-core machine it takes longer than the suite's 300 s per test
@pytest.mark.timeout(900)
@pytest.mark.parametrize("page", [p.relative_to(ROOT).as_posix() for p in run_docs.PAGES])
def test_page_runs_as_written_and_prints_what_it_shows(page, tmp_path):
    problems = run_docs.check(ROOT / page, tmp_path)
    assert not problems, "\n".join(problems) + f"\n(regenerate with: python scripts/run_docs.py --write {page})"


def test_a_drifted_figure_is_caught_and_a_wider_column_is_not():
    shown = "T_f rmse 0.0247  fit % 87.3\n"
    assert run_docs.differences(shown, "T_f rmse  0.0247  fit % 87.31\n", 0.005) == []
    assert run_docs.differences(shown, "T_f rmse 0.0249  fit % 87.3\n", 0.005) == ["page 0.0247, run 0.0249"]
    assert run_docs.differences(shown, "F_r rmse 0.0247  fit % 87.3\n", 0.005)[0].startswith("text differs")


def test_an_output_block_shows_the_lines_its_directive_keeps():
    page = "```sh\necho x\n```\n\n<!-- docs: output match=a drop=b head=2 width=10 -->\n```\n```\n"
    blocks = run_docs.parse(page)
    assert blocks[1].output_of is blocks[0] and blocks[1].options == {"match": "a", "drop": "b", "head": "2",
                                                                       "width": "10"}
    assert run_docs.render(blocks[1], "a1\nab\nc\naaaaaaaaaaaaaa\na3\n") == "a1\naaaaaa ...\n"


def test_a_failing_page_is_reported_and_the_others_still_run(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(run_docs, "ROOT", tmp_path)
    bad, good = tmp_path / "bad.md", tmp_path / "good.md"
    bad.write_text("```sh\nexit 3\n```\n")
    good.write_text("```sh\necho hi\n```\n\n```\nhi\n```\n")
    assert run_docs.main([str(bad), str(good)]) == 1
    err = capsys.readouterr().err
    assert "bad.md: `exit 3` exited 3" in err and "good.md: in sync" in err
