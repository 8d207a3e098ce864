"""The layer contract (pyproject.toml [tool.importlinter]) holds for the tree, and `lint-imports`
refuses a tree with an import against it: each wrong import below is added to a copy of the
packages and must break the contract it names."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("epsrig", "procedures", "identification", "rig", "estimator")
LINT = Path(sys.executable).parent / "lint-imports"


def _lint(root: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run([str(LINT), "--no-cache", "--config", str(root / "pyproject.toml")], cwd=root,
                          env=env, capture_output=True, text=True, timeout=120)


def test_tree_keeps_the_contracts():
    p = _lint(REPO)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "0 broken" in p.stdout


@pytest.mark.parametrize("module, source, contract", [
    ("rig/x.py", "from rig.sim import world\n", "The rig's drivers do not import rig.sim"),
    ("rig/sim/x.py", "import estimator.core\n", "rig.sim knows neither"),
    ("estimator/x.py", "from procedures import engine\n", "Layers"),
    ("rig/x.py", "import epsrig.log\nimport identification.frf\n", "Layers"),
    ("procedures/x.py", "import rig.sim.plant\n", "Only rig.backends imports rig.sim"),
    ("procedures/session.py", "from rig.sim.faults import parse_fault\n", "Only rig.backends imports rig.sim"),
    # the backend table may read the sim's config and fault specs, not load its world statically
    ("rig/backends.py", "from rig.sim.config import SimRigConfig\nfrom rig.sim.faults import parse_fault\n"
                        "from rig.sim import world\n", "The rig's drivers do not import rig.sim"),
    ("identification/x.py", "from epsrig.commands import fit\n", "Nothing below the CLI"),
    ("procedures/x.py", "from epsrig.app import fit_friction\n", "Only the CLI imports the application layer"),
    ("epsrig/app/x.py", "from epsrig.commands import fit\n", "Layers"),
])
def test_wrong_import_breaks_the_contract(tmp_path, module, source, contract):
    for pkg in PACKAGES:
        shutil.copytree(REPO / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    assert _lint(tmp_path).returncode == 0  # the copy itself is clean
    (tmp_path / module).write_text(f'"""A module against the layer contract."""\n\n{source}')
    p = _lint(tmp_path)
    assert p.returncode != 0
    # "NAME BROKEN", or "NAME BROKEN (2 ignored imports)" for a contract that ignores some
    broken = [ln for ln in p.stdout.splitlines() if re.search(r" BROKEN( \(.*\))?$", ln.rstrip())]
    assert any(contract in ln for ln in broken), p.stdout
    name = module.removesuffix(".py").replace("/", ".")
    assert name in p.stdout
