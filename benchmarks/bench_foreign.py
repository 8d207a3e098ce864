"""The README's loop on logs of a rig epsrig did not simulate, through the CLI with default options.

``python -m benchmarks.bench_foreign DIR [--json] [--work WORK]``: DIR holds one folder per unit,
each with CSV exports (plain or compressed) of a preload run (``preload.csv*``), a sine sweep
(``sweep.csv*``), a held-out sweep no fit sees (``sweep_b.csv*``) and optionally a low-speed grid
(``lowspeed.csv*``), and a ``truth.json`` whose ``expected`` names the hidden effect (``none``, an
effect name, or a list of names for a pair). Per unit it runs what a user would:

    epsrig import preload.csv.gz --out preload.mcap        (every CSV of the unit)
    epsrig fit friction preload.mcap --out static.toml
    epsrig fit lugre sweep.mcap --params static.toml --out base.toml
    epsrig diagnose preload.mcap sweep.mcap [lowspeed.mcap] --params base.toml
    epsrig fit friction preload.mcap sweep.mcap [lowspeed.mcap] --with E1 [--with E2] --params base.toml --out fixed.toml
    epsrig estimate sweep_b.mcap --params base.toml        (and --params fixed.toml)

and prints per unit the verdict and the effects named against the expected ones, the pointer's
signal for a verdict none, the named effects diagnose calls immaterial to the estimate, and the
rack-force RMS error on the held-out sweep before and after the
refit, and the share of the error above the no-effect floor (the units whose `expected` is
``none``, after the same flow) that the refit removed. A step that fails is reported with its
command's message; the other units go on.

As a `make bench` module (`run()`), DIR is ``$EPSRIG_FOREIGN_RIG``; without it the module returns
no rows (the units are not in the repository).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

RUNS = ("preload", "sweep", "sweep_b", "lowspeed")


@dataclass
class UnitResult:
    unit: str
    expected: list[str]
    verdict: str = ""
    named: list[str] = field(default_factory=list)
    #: the effects with held-out inclusion weight >= 0.5 (identification.support), by weight
    supported: list[str] = field(default_factory=list)
    pointer: str | None = None
    #: named effects diagnose reports as immaterial to the estimate (identification.rack_gain)
    immaterial: list[str] = field(default_factory=list)
    rmse_before: float | None = None
    rmse_after: float | None = None
    failed: str | None = None
    seconds: float = 0.0

    @property
    def right(self) -> bool:
        """All expected effects named and nothing else (`none` expects no name; `signal:NAME` no name
        and the pointer on NAME or its sign)."""
        if self.failed is not None:
            return False
        sig = [e.split(":", 1)[1] for e in self.expected if e.startswith("signal:")]
        want = [e for e in self.expected if e != "none" and not e.startswith("signal:")]
        return sorted(self.named) == sorted(want) and all(self.pointer in (s, f"sign({s})") for s in sig)


def _cli(*args) -> dict:
    """`epsrig ARGS --json` in-process; its JSON document, RuntimeError with its stderr otherwise."""
    from epsrig.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([*map(str, args), "--json"])
    if code != 0:
        last = [ln for ln in err.getvalue().splitlines() if ln.strip()]
        raise RuntimeError(f"epsrig {' '.join(map(str, args[:2]))}: {last[-1] if last else f'exit {code}'}")
    return json.loads(out.getvalue())


def _csv(unit: Path, run: str) -> Path | None:
    hits = sorted(unit.glob(f"{run}.csv*"))
    return hits[0] if hits else None


def _expected(unit: Path) -> list[str]:
    """truth.json's `expected`: "none", an effect, "a+b" (a pair), "signal:NAME" (verdict none with
    the pointer on NAME), or a list of effects."""
    exp = json.loads((unit / "truth.json").read_text()).get("expected", "none")
    return [str(e) for e in exp] if isinstance(exp, list) else str(exp).split("+")


def run_unit(unit: Path, work: Path) -> UnitResult:
    """The loop on one unit (module docstring); logs and params under `work`."""
    t0 = time.perf_counter()
    res = UnitResult(unit.name, _expected(unit))
    work.mkdir(parents=True, exist_ok=True)
    try:
        logs = {}
        for run in RUNS:
            src = _csv(unit, run)
            if src is not None:
                logs[run] = work / f"{run}.mcap"
                _cli("import", src, "--out", logs[run], "--force")
        static, base, fixed = work / "static.toml", work / "base.toml", work / "fixed.toml"
        _cli("fit", "friction", logs["preload"], "--out", static)
        _cli("fit", "lugre", logs["sweep"], "--params", static, "--out", base)
        seen = [logs[r] for r in ("preload", "sweep", "lowspeed") if r in logs]
        doc = _cli("diagnose", *seen, "--params", base)
        res.verdict, res.named = doc["verdict"], list(doc.get("effects_named") or [])
        inc = (doc.get("support") or {}).get("inclusion", {})
        res.supported = [k for k, v in sorted(inc.items(), key=lambda kv: -kv[1]) if v >= 0.5]
        res.immaterial = [r["name"] for r in doc.get("effects", []) if r.get("named") and r.get("rack_force")
                          and not r["rack_force"]["material"]]
        ptr = doc.get("pointer") or {}
        res.pointer = ptr.get("signal") if ptr.get("structure") else None
        res.rmse_before = _cli("estimate", logs["sweep_b"], "--params", base)["rmse"]
        if res.named:
            withs = [a for e in res.named for a in ("--with", e)]
            _cli("fit", "friction", *seen, *withs, "--params", base, "--out", fixed)
            res.rmse_after = _cli("estimate", logs["sweep_b"], "--params", fixed)["rmse"]
    except (RuntimeError, KeyError) as e:
        res.failed = str(e) if isinstance(e, RuntimeError) else f"{unit}: no {e} run"
    res.seconds = time.perf_counter() - t0
    return res


def run_dir(root: Path, work: Path | None = None, progress=None) -> list[UnitResult]:
    units = sorted(p for p in Path(root).iterdir() if p.is_dir() and (p / "truth.json").exists())
    if not units:
        raise SystemExit(f"{root}: no unit folders (a folder with truth.json and CSV runs)")
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(work) if work else Path(tmp)
        for u in units:
            if progress:
                progress(f"{u.name} ...")
            out.append(run_unit(u, base / u.name))
    return out


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def floor(rows: list[UnitResult]) -> float | None:
    """The no-effect floor: the median held-out rack-force error of the units without a hidden
    effect after the same flow (None without such a unit)."""
    vals = sorted(r.rmse_before for r in rows if r.expected == ["none"] and r.rmse_before is not None)
    return vals[len(vals) // 2] if vals else None


def excess_removed(r: UnitResult, fl: float | None) -> float | None:
    """The share of the error above the floor that the refit removed on the held-out sweep."""
    if fl is None or r.rmse_before is None or r.rmse_after is None or r.rmse_before <= fl:
        return None
    return (r.rmse_before - r.rmse_after) / (r.rmse_before - fl)


def table(rows: list[UnitResult]) -> str:
    head = ("unit", "expected", "named", "ok", "supported", "pointer", "immaterial", "F_r rmse base N", "refit N",
            "excess removed", "s")
    lines = [head]
    fl = floor(rows)
    for r in rows:
        ex = excess_removed(r, fl)
        lines.append((r.unit, "+".join(r.expected), "+".join(r.named) or "none", "yes" if r.right else "no",
                      "+".join(r.supported) or "none", r.pointer or "-", "+".join(r.immaterial) or "-",
                      _fmt(r.rmse_before), _fmt(r.rmse_after),
                      "-" if ex is None else f"{100 * ex:.0f} %", f"{r.seconds:.0f}"))
    w = [max(len(str(ln[i])) for ln in lines) for i in range(len(head))]
    txt = ["  ".join(str(c).ljust(w[i]) for i, c in enumerate(ln)).rstrip() for ln in lines]
    txt.insert(1, "  ".join("-" * x for x in w))
    txt += [f"{r.unit}: failed: {r.failed}" for r in rows if r.failed]
    n_ok = sum(r.right for r in rows)
    txt.append(f"{n_ok} of {len(rows)} units: the expected effects named and nothing else"
               + (f"; no-effect floor {fl:.1f} N (held-out sweep of the units without an effect)" if fl else ""))
    return "\n".join(txt)


def run(quick: bool = False) -> dict:
    root = os.environ.get("EPSRIG_FOREIGN_RIG")
    if not root:
        return {}
    rows = run_dir(Path(root))
    n_ok = sum(r.right for r in rows)
    return {"foreign_units_right": {"value": n_ok, "unit": f"of {len(rows)}", "peer": "units in $EPSRIG_FOREIGN_RIG",
                                    "ratio": n_ok / len(rows), "units": [asdict(r) for r in rows]}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_foreign", description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", metavar="DIR", help="folder of unit folders (CSV runs + truth.json)")
    ap.add_argument("--work", metavar="DIR", help="keep the imported logs and params here (default: a temporary folder)")
    ap.add_argument("--json", action="store_true", help="one JSON document on stdout")
    a = ap.parse_args(argv)
    rows = run_dir(Path(a.dir), Path(a.work) if a.work else None,
                   progress=lambda s: print(s, file=sys.stderr, flush=True))
    if a.json:
        print(json.dumps([{**asdict(r), "right": r.right} for r in rows], indent=1))
    else:
        print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
