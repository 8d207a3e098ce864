"""docs/how-to/add-a-procedure.md: the page's code, the `Hold` procedure and its pytest file on
`procedures.testing.FakeRig`, runs as written, and its tests pass."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "how-to" / "add-a-procedure.md"


def test_the_page_code_runs_and_its_tests_pass(tmp_path):
    blocks = re.findall(r"^```python\n(.*?)^```", PAGE.read_text(), re.S | re.M)
    assert len(blocks) == 3, "the page has the parameters, the procedure and its tests"
    test_file = tmp_path / "test_hold.py"
    test_file.write_text("\n\n".join(blocks))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", test_file.name],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    assert re.search(r"^2 passed", p.stdout, re.M), p.stdout
