"""epsrig installed like any Python package: a wheel (not the editable install of `make install`) in a
fresh virtual environment works from an empty folder, with the config shipped as package data, and
writes its logs to ./logs of that folder, nothing into the checkout it was built from.

The wheel is built from a copy of the checkout (the build writes build/ and *.egg-info next to the
sources), without build isolation so that nothing is downloaded. The fresh venv gets no pip and no
dependencies of its own: a .pth file points it at this venv's site-packages for the third-party
packages. A .pth line only adds a folder to sys.path, the .pth files in that folder are not run, so
the editable finder of this venv stays out and `import epsrig` can only find the wheel's copy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: a short sweep: 1 s chirp with 0.2 s quiet and fade times, about 1.6 s of rig time
SHORT_SWEEP = ["--set", "T_sweep=1", "--set", "t_pre=0.2", "--set", "t_post=0.2", "--set", "t_fade=0.2"]


def _sources(dst: Path) -> None:
    """The checkout's files as `pip install .` sees them (tracked and untracked, ignored ones left out)."""
    out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                         capture_output=True, check=True)
    for rel in filter(None, out.stdout.decode().split("\0")):
        src = ROOT / rel
        if src.is_file():  # a tracked file deleted in the working tree is not part of the build
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            (dst / rel).write_bytes(src.read_bytes())


def _tree(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_mtime_ns, p.stat().st_size) for p in root.rglob("*")}


class Installed:
    def __init__(self, base: Path):
        self.src, self.dist, self.env = base / "src", base / "dist", base / "venv"
        self.src.mkdir()
        _sources(self.src)
        subprocess.run([sys.executable, "-m", "pip", "wheel", str(self.src), "--no-deps", "--no-build-isolation",
                        "--no-index", "-q", "-w", str(self.dist)], check=True, capture_output=True)
        (self.wheel,) = self.dist.glob("epsrig-*.whl")
        venv.EnvBuilder(with_pip=False).create(self.env)
        self.python = self.env / "bin" / "python"
        self.epsrig = self.env / "bin" / "epsrig"
        purelib = subprocess.run([str(self.python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                 capture_output=True, text=True, check=True).stdout.strip()
        Path(purelib, "project_venv_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
        subprocess.run([sys.executable, "-m", "pip", "--python", str(self.python), "install", "--no-deps",
                        "--no-index", "--no-compile", "-q", str(self.wheel)], check=True, capture_output=True)
        self.src_tree = _tree(self.src)  # after the build: from here on nothing may change in the checkout
        self.env_vars = {k: v for k, v in os.environ.items()
                         if k not in ("EPSRIG_CONFIG_DIR", "EPSRIG_LOGS_DIR", "PYTHONPATH", "VIRTUAL_ENV")}

    def run(self, *args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess:
        out = subprocess.run([str(self.epsrig), *args], cwd=cwd, env=self.env_vars, capture_output=True,
                             text=True, timeout=600)
        if check:
            assert out.returncode == 0, f"epsrig {' '.join(args)}: exit {out.returncode}\n{out.stderr}"
        return out


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Installed:
    return Installed(tmp_path_factory.mktemp("wheel"))


def test_the_wheel_ships_the_config_as_package_data(installed):
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    shipped = {str(p.relative_to(ROOT / "config")) for p in (ROOT / "config").rglob("*")
               if p.is_file() and p.suffix in (".toml", ".dbc", ".eds")}
    assert shipped and {f"epsrig/_config/{n}" for n in shipped} <= names
    assert not [n for n in names if n.startswith("config/")], "no top-level config package in site-packages"
    from setuptools import find_packages

    code = find_packages(str(ROOT), include=["epsrig*", "rig*", "estimator*", "identification*", "procedures*"])
    missing = [p for p in code if f"{p.replace('.', '/')}/__init__.py" not in names]
    assert not missing, f"packages of the checkout missing from the wheel: {missing}"


def test_the_fresh_venv_imports_the_wheel_not_the_checkout(installed, tmp_path):
    code = ("import json, epsrig, procedures, rig; from epsrig.config import default_config_dir; "
            "print(json.dumps([epsrig.__file__, procedures.__file__, rig.__file__, str(default_config_dir())]))")
    out = subprocess.run([str(installed.python), "-c", code], cwd=tmp_path, env=installed.env_vars,
                         capture_output=True, text=True, check=True)
    for f in json.loads(out.stdout):
        assert Path(f).is_relative_to(installed.env), f"{f} is not the wheel's (in {installed.env})"


def test_check_and_a_sweep_from_an_empty_folder_log_there(installed, tmp_path):
    lab = tmp_path / "empty"
    lab.mkdir()
    installed.run("check", "--rig", "sim", cwd=lab)
    out = installed.run("run", "sine-sweep", *SHORT_SWEEP, "--no-live", cwd=lab)
    log = Path(out.stdout.strip().splitlines()[-1])
    assert log.parent == lab / "logs" and log.suffix == ".mcap" and log.stat().st_size > 0
    assert sorted(p.name for p in lab.iterdir()) == ["logs"], "the run wrote only its log"
    assert _tree(installed.src) == installed.src_tree, "the run wrote into the checkout the wheel came from"


def test_init_writes_a_lab_folder_whose_config_overrides_file_by_file(installed, tmp_path):
    lab = tmp_path / "lab"
    installed.run("init", str(lab), cwd=tmp_path)
    assert (lab / "README.txt").is_file() and (lab / "config" / "rig.sim.toml").is_file()
    again = installed.run("init", str(lab), cwd=tmp_path, check=False)
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1 and "--force" in again.stderr
    # the lab edits one procedure file and deletes the rig file: that one comes from the shipped config
    sweep = lab / "config" / "procedures" / "sine-sweep.toml"
    sweep.write_text(sweep.read_text().replace("T_sweep = 30.0", "T_sweep = 7.0"))
    (lab / "config" / "rig.sim.toml").unlink()
    plan = json.loads(installed.run("run", "sine-sweep", "--dry-run", "--json", cwd=lab).stdout)
    assert plan["params"]["T_sweep"] == 7.0
    listed = json.loads(installed.run("procedures", "--json", cwd=lab).stdout)["procedures"]
    procs = {p["name"]: p["file"] for p in listed}
    assert Path(procs["sine-sweep"]) == sweep.resolve()
    assert Path(procs["step"]).is_relative_to(lab.resolve())
    missing = installed.run("run", "sine-sweep", "--rig", "nowhere", "--dry-run", cwd=lab, check=False)
    assert missing.returncode == 2 and str(lab.resolve() / "config") in missing.stderr
    assert str(installed.env) in missing.stderr, "the error lists the shipped config too"
