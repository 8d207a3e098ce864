"""The loop's last step, measured: for each hidden effect with the mismatch world on, the rack-force
RMS error on a fresh run with the baseline params (`fit friction` + `fit lugre`) and with the refit
(`fit friction ... --with EFFECT`, on the same logs the diagnosis saw; it refits the LuGre
parameters with the effect on the sweep they were fitted on), three ways: `estimate` (offline), the
online estimator of `run` (the log's /estimator channel) and `compare`.

Worlds and logs: `benchmarks.study_worlds` (seed 0, cached under $EPSRIG_STUDY_LOGS), with the
procedure's default preloads of both load signs (`--one-sign`: the study's one-sign grid). The fresh runs
use seed 100 of the same world: a sine sweep, and a run of the procedure in which the effect shows
(preload-id for the friction-level effects, the case's extra experiment where it has one). The
acceptance asks >= 30 % less error with the refit, offline and online, and offline within 10 % of
`compare`.

The no-effect floor of each row is measured the same way in the same world with the effect off
(`Case.without_effects`: the same grid, runs and seeds, params fitted on its own logs): what the
estimator's error is when nothing is missing. A refit can remove at most `before - floor`, so each
row also gives the share of that excess it removed. `--size K` multiplies the hidden effect's size
(`study_worlds.SIZE_KEY`) by K.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.study_worlds import (
    EFFECT_SETS,
    SWEEP,
    Case,
    case_logs,
    cases,
    preload_grid,
    run_cli,
    run_sets,
)

FRESH_SEED = 100


def _fresh(proc: str, kw: dict, sets, params: Path, path: Path) -> Path:
    from procedures.session import run_procedure

    if not path.exists():
        res = run_procedure(proc, sets=run_sets(kw) + [f"seed={FRESH_SEED}", *sets], path=path, live=False,
                            progress=False, estimator=True, params_path=params, rig="sim-direct")
        if not res.completed:
            raise RuntimeError(f"{proc} {path}: {res.reason}")
    return path


def _online(path: Path) -> float:
    from epsrig.log import LogReader

    s = LogReader(path).signals(["F_r", "F_r_hat"])
    e = s["F_r_hat"] - s["F_r"]
    return float(np.sqrt(np.mean(e[np.isfinite(e)] ** 2)))


def _baseline(logs: list[Path], d: Path) -> Path:
    """The user's baseline params: `fit friction` on the preload-id, `fit lugre` on the sweep."""
    run_cli("fit", "friction", logs[0], "--out", d / "f.toml")
    run_cli("fit", "lugre", logs[1], "--params", d / "f.toml", "--out", d / "base.toml")
    return d / "base.toml"


def _errors(proc: str, kw: dict, sets, P: Path, path: Path) -> dict:
    log = _fresh(proc, kw, sets, P, path)
    cmp = run_cli("compare", log, "--params", P)["logs"][0]["models"][0]["rack_force"]["rmse"]
    return {"estimate": run_cli("estimate", log, "--params", P)["rmse"], "online": _online(log), "compare": cmp}


def _runs(case: Case, both_signs: bool) -> list[tuple[str, dict]]:
    """The fresh runs of a case: a sweep, and its extra experiment or else the preload-id."""
    return [("sine-sweep", SWEEP)] + ([case.extra[0]] if case.extra
                                      else [("preload-id", preload_grid(case, both_signs=both_signs))])


def _floor(name: str, size: float) -> tuple[str, Case]:
    """The effect's no-effect world and its tag: effects whose worlds differ only in the effect share
    one floor (logs, fit, fresh runs)."""
    floor_case = cases(size)[f"effect:{name}"].without_effects()
    tag = hashlib.sha1(repr((floor_case.sets, sorted(floor_case.pre.items()), floor_case.extra)).encode()).hexdigest()[:8]
    return tag, floor_case


def floor_errors(task: tuple) -> dict:
    """(tag, floor case, root, work, both_signs) -> the errors per fresh run with the floor's own params."""
    tag, floor_case, root, work, both_signs = task
    fd = work / f"floor-{tag}"
    fd.mkdir(exist_ok=True)
    floor_base = fd / "base.toml"
    if not floor_base.exists():
        _baseline(case_logs(f"floor:{tag}", floor_case, 0, root, both_signs=both_signs), fd)
    return {proc: _errors(proc, kw, floor_case.sets, floor_base, fd / f"fresh-{proc}.mcap")
            for proc, kw in _runs(floor_case, both_signs)}


def effect_errors(task: tuple) -> dict:
    """(effect, root, work, both_signs, size) -> per fresh run the errors with the baseline and the refit."""
    name, root, work, both_signs, size = task
    key = f"effect:{name}"
    case = cases(size)[key]
    logs = case_logs(key, case, 0, root, both_signs=both_signs)
    d = work / name
    d.mkdir(parents=True, exist_ok=True)
    base = _baseline(logs, d)
    run_cli("fit", "friction", *logs, "--with", name, "--params", base, "--out", d / "fix.toml")
    return {proc: {label: _errors(proc, kw, case.sets, d / f"{label}.toml", d / f"fresh-{proc}-{label}.mcap")
                   for label in ("base", "fix")} for proc, kw in _runs(case, both_signs)}


def _row(b: dict, f: dict, z: dict) -> dict:
    return {"base": b, "fix": f, "floor": z,
            "reduction": {k: 1.0 - f[k] / b[k] for k in ("estimate", "online", "compare")},
            "excess_removed": {k: (b[k] - f[k]) / (b[k] - z[k]) if b[k] > z[k] else float("nan")
                               for k in ("estimate", "online")},
            "estimate_vs_compare": f["estimate"] / f["compare"] - 1.0}


def refit_cases(names: list[str], root: Path, work: Path, both_signs: bool = True, size: float = 1.0,
                scheduler: str | None = None, workers: int = 0) -> dict:
    """Per effect of `names` its rows (per fresh run: base, fix, floor, reduction, share of the excess
    removed), or the `epsrig.scale.Failed` that stopped it. `both_signs`: the procedure's default
    preloads of both load signs (the user's flow); `size`: the hidden effect's size times the rig
    config's. The effects and their floors (each shared floor once, so no two tasks write one file)
    are Dask tasks (`epsrig.scale`: a local cluster of `workers` processes, 0 all cores, 1 none; or
    the cluster at `scheduler`); the figures are those of a serial run."""
    from epsrig.scale import Failed, run_cases

    floors = {n: _floor(n, size) for n in names}
    tags = dict(floors.values())
    tasks = [(floor_errors, (t, c, root, work, both_signs)) for t, c in tags.items()]
    tasks += [(effect_errors, (n, root, work, both_signs, size)) for n in names]
    done = run_cases(_call, tasks, names=[f"floor {a[0]}" if fn is floor_errors else a[0] for fn, a in tasks],
                     scheduler=scheduler, workers=workers, desc="refit study")
    floor_of = dict(zip(tags, done[:len(tags)], strict=True))
    out: dict = {}
    for n, eff in zip(names, done[len(tags):], strict=True):
        z = floor_of[floors[n][0]]
        if isinstance(eff, Failed) or isinstance(z, Failed):
            out[n] = eff if isinstance(eff, Failed) else Failed(n, f"its floor: {z.error}")
            continue
        out[n] = {proc: _row(rows["base"], rows["fix"], z[proc]) for proc, rows in eff.items()}
    return out


def _call(task: tuple):
    fn, arg = task
    return fn(arg)


def run(quick: bool = False, scheduler: str | None = None, workers: int = 0) -> dict:
    from epsrig.scale import Failed

    root = Path(os.environ.get("EPSRIG_STUDY_LOGS", Path(tempfile.gettempdir()) / "epsrig-diagnose-study"))
    work = Path(tempfile.mkdtemp(prefix="epsrig-refit-"))
    names = ["inertia_error", "torque_offset"] if quick else list(EFFECT_SETS)
    res = {}
    for n, r in refit_cases(names, root, work, scheduler=scheduler, workers=workers).items():
        if isinstance(r, Failed):
            print(n, "not measured:", r.error, flush=True)
            continue
        res[n] = r
        print(n, json.dumps(r), flush=True)
    out = {}
    for n, r in res.items():
        best = max(r.values(), key=lambda x: x["reduction"]["estimate"])
        out[f"refit.{n}"] = {"value": round(100 * best["reduction"]["estimate"], 1), "unit": "% less RMS error",
                             "peer": ">= 30 %", "ratio": best["fix"]["estimate"] / best["base"]["estimate"]}
        share = best["excess_removed"]["estimate"]  # nan: the effect cost nothing above the floor
        out[f"refit.{n}.excess_removed"] = {"value": None if np.isnan(share) else round(100 * share),
                                            "unit": "% of (before - no-effect floor)", "peer": "100 %",
                                            "ratio": share}
    return out


if __name__ == "__main__":
    # python -m benchmarks.bench_refit ROOT [EFFECT,...] [--one-sign] [--size K] [--workers N | --scheduler ADDRESS]
    # (--workers 1: serial, in this process)
    import sys
    import time

    from epsrig.scale import Failed

    argv = sys.argv[1:]
    size = float(argv.pop(argv.index("--size") + 1)) if "--size" in argv else 1.0
    workers = int(argv.pop(argv.index("--workers") + 1)) if "--workers" in argv else 0
    scheduler = argv.pop(argv.index("--scheduler") + 1) if "--scheduler" in argv else None
    a = [x for x in argv if not x.startswith("--")]
    root = Path(a[0])
    work = Path(tempfile.mkdtemp(prefix="epsrig-refit-"))
    print("work:", work, flush=True)
    t0 = time.perf_counter()
    names = a[1].split(",") if len(a) > 1 else list(EFFECT_SETS)
    for n, r in refit_cases(names, root, work, both_signs="--one-sign" not in argv, size=size,
                            scheduler=scheduler, workers=workers).items():
        if isinstance(r, Failed):  # a fit that refuses these logs: the figure is not measured
            print(f"{n:20s} not measured: {r.error}", flush=True)
            continue
        for proc, row in r.items():
            b, f, z = row["base"], row["fix"], row["floor"]
            print(f"{n:20s} {proc:16s} base est {b['estimate']:6.1f} onl {b['online']:6.1f} cmp {b['compare']:6.1f} | "
                  f"fix est {f['estimate']:6.1f} onl {f['online']:6.1f} cmp {f['compare']:6.1f} | "
                  f"floor est {z['estimate']:6.1f} onl {z['online']:6.1f} | reduction "
                  + " ".join(f"{k} {100 * v:5.1f} %" for k, v in row["reduction"].items())
                  + " | of the excess " + " ".join(f"{k} {100 * v:5.0f} %" for k, v in row["excess_removed"].items())
                  + f" | est/cmp {100 * row['estimate_vs_compare']:+.1f} %", flush=True)
    print(f"wall {time.perf_counter() - t0:.1f} s", file=sys.stderr)
