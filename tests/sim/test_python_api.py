"""docs/how-to/python-api.md: the page's example runs as a script in an empty folder on short
simulated logs with the README's hidden effect, and prints the before/after rack-force error; the
results' JSON is what the commands print."""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import SHORT

from epsrig.cli import main

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "how-to" / "python-api.md"
HIDE = ("rig.sim.effects.rotor_angle_ripple.enabled=true",)  # the README's loop
#: the short preload-id at the speeds whose windows hold a constant speed against the cogging (below
#: 20 rad/s the README's run drops them all), both load signs as the default run
PRELOAD = {**SHORT["preload-id"], "preloads": [-3000.0, -1500.0, 0.0, 1500.0, 3000.0], "omega_rot": [20.0, 40.0]}
BEFORE_AFTER = re.compile(r"^rack-force RMS error: before (\d+\.\d) N, after (\d+\.\d) N$", re.M)


def _example() -> str:
    blocks = re.findall(r"^```python\n(.*?)^```", PAGE.read_text(), re.S | re.M)
    assert len(blocks) == 1, "the page has one example"
    return blocks[0]


@pytest.fixture(scope="module")
def loop_logs(sim_log) -> tuple[Path, Path]:
    pre = sim_log("preload-id", rig="sim-direct", sets=HIDE, **PRELOAD)
    sweep = sim_log("sine-sweep", rig="sim-direct", sets=HIDE, **SHORT["sine-sweep"])
    return pre, sweep


def test_the_page_example_prints_the_error_before_and_after(loop_logs, tmp_path):
    (tmp_path / "loop").mkdir()
    for log, name in zip(loop_logs, ("preload.mcap", "sweep.mcap"), strict=True):
        shutil.copy(log, tmp_path / "loop" / name)
    (tmp_path / "example.py").write_text(_example())
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=280)
    assert p.returncode == 0, p.stderr[-3000:]
    print(p.stdout)
    m = BEFORE_AFTER.search(p.stdout)
    assert m, p.stdout
    before, after = map(float, m.groups())
    assert "diagnose names: rotor_angle_ripple" in p.stdout, p.stdout
    assert after < before
    assert {f.name for f in tmp_path.iterdir()} >= {"base.toml", "lugre.toml", "fixed.toml"}


def _cli_json(*args) -> dict:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        assert main([*map(str, args), "--json"]) == 0
    return json.loads(buf.getvalue())


def test_to_json_is_what_the_command_prints(loop_logs, tmp_path):
    """The same fit through the API and through the command: the same JSON document."""
    from epsrig.app import fit_friction, fit_lugre

    pre, sweep = loop_logs
    api = fit_friction([pre], out=tmp_path / "a.toml", quiet=True)
    cli = _cli_json("fit", "friction", pre, "--out", tmp_path / "c.toml")
    assert json.loads(json.dumps(api.to_json())) == {**cli, "out": str(tmp_path / "a.toml")}
    assert (tmp_path / "a.toml").read_text() == (tmp_path / "c.toml").read_text()
    shown = repr(api).splitlines()
    assert shown[0].startswith("<FrictionFit: eq. (3) from") and all(ln in api.lines() for ln in shown[1:])
    assert [ln.split()[0] for ln in shown[1:]] == list(api.doc["params"])
    lug = fit_lugre([sweep], tmp_path / "a.toml")
    assert json.loads(json.dumps(lug.to_json())) == _cli_json("fit", "lugre", sweep, "--params", tmp_path / "a.toml")


def test_the_lazy_names_are_the_ones_type_checkers_see():
    """epsrig.app loads its names on first use; its TYPE_CHECKING imports (what editors and type
    checkers see) must name the same modules, and every name must resolve."""
    import ast
    import importlib

    import epsrig.app as app_pkg

    tree = ast.parse((ROOT / "epsrig" / "app" / "__init__.py").read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    seen = {a.name: node.module for node in block.body if isinstance(node, ast.ImportFrom) for a in node.names}
    assert seen == app_pkg._HOME
    for name in app_pkg.__all__:
        assert getattr(app_pkg, name) is getattr(importlib.import_module(f"epsrig.app.{seen[name]}"), name)


def test_the_command_line_starts_without_the_numerical_stack():
    """`epsrig --help` builds every command's parser: none of them may pull numpy, scipy or the
    simulated rig in (the application layer loads them when a command runs)."""
    code = ("import sys, epsrig.cli; epsrig.cli.build_parser(); "
            "print(sorted(m for m in ('numpy', 'scipy', 'rig.sim', 'identification') if m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert p.stdout.strip() == "[]", p.stdout
