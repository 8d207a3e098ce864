"""No hidden effect, after the suggested experiments: how often the verdict stays `none`.

Per seed: the standard pair of `benchmarks.study_worlds` (preload-id + sine-sweep on the
signal-level simulated rig, `run_procedure(..., rig="sim-direct")`) on the mismatch world without a
hidden effect (`variant:all`: every mismatch variant on, so the baseline model is wrong in every
way the study knows, but no library effect is in the plant); then what `epsrig diagnose` decides
(`identification.diagnose.diagnose` + `experiment_design.advise`), every suggested experiment run
with the parameters `next_experiments` prints (their quick settings, `QUICK`), and the same
decision on all logs together (`experiment_design.named`). A hit: nothing named. Acceptance: >= 19
of 20 seeds (the issue's false-alarm budget for the whole loop, 5 %).

Logs are cached under $EPSRIG_STUDY_LOGS (default: a folder in the system temp dir) by case, seed,
procedure and a hash of its parameters, so a second run only diagnoses. `--quick`: 2 seeds.
Details per seed go to $EPSRIG_STUDY_OUT (JSON) when set.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from pathlib import Path

from benchmarks.study_worlds import Case, case_logs, case_tag, cases, make_log

SEEDS_FULL = 20
SEEDS_QUICK = 2
NEED = 19 / 20
WORLD = "variant:all"
#: the experiments' quick settings (what `epsrig investigate --quick` and `epsrig demo` run): the
#: full ones take ~3 min of rig time per seed, the quick ones ~1 min, with the same procedures
QUICK = True


def _decide(paths: list[Path], params, quick: bool = QUICK):
    """What `epsrig diagnose` finds on these logs (the forward selection, the advice)."""
    from epsrig.app import diagnose_data
    from identification.effect_data import prepare_log

    return diagnose_data([prepare_log(p, params) for p in paths], params, quick=quick)


def experiment_log(key: str, case: Case, seed: int, root: Path, proc: str, sets: dict[str, str]) -> Path:
    """One suggested experiment on the case's rig (made if not in `root`)."""
    h = hashlib.sha1(json.dumps(sorted(sets.items())).encode()).hexdigest()[:8]
    return make_log(Path(root) / f"{case_tag(key)}-s{seed}-x-{proc}-{h}.mcap", proc,
                    [f"{k}={v}" for k, v in sets.items()] + [f"seed={seed}", *case.sets], f"{key} seed {seed}")


def loop_case(key: str, case: Case, seed: int, root: Path, params, quick: bool = QUICK) -> dict:
    """Standard pair -> decision -> the suggested experiments -> decision on all logs."""
    t0 = time.perf_counter()
    paths = case_logs(key, case, seed, root, quick=True)
    res_before = _decide(paths, params, quick)
    before = res_before.to_json()
    runs = [(s["procedure"], s["params"]) for s in before["next_experiments"]]
    paths += [experiment_log(key, case, seed, root, p, kw) for p, kw in runs]
    res_after = _decide(paths, params, quick)
    after = res_after.to_json()
    named = res_after.named
    return {"seed": seed, "named_pair": res_before.named, "experiments": [p for p, _ in runs],
            "pair": _summary(before), "all": _summary(after),
            "named": named, "verdict": named[0] if named else "none", "hit": not named,
            "lash": (after.get("lash_test") or {}).get("lash"),
            "best": [(r["name"], round(r["error_reduction"], 3), round(r["p_value"], 5))
                     for r in after["effects"][:3]],
            "seconds": time.perf_counter() - t0}


def _summary(doc: dict) -> dict:
    """What a decision showed: the ambiguous groups, the experiments with what they separate, and
    each candidate's held-out error reduction and fitted parameters."""
    return {"ambiguous": [g["effects"] for g in doc["ambiguous"]],
            "unexcited": [u["effect"] for u in doc["unexcited"]],
            "next": [{"procedure": s["procedure"], "params": s["params"], "separates": s["separates"]}
                     for s in doc["next_experiments"]],
            "effects": {r["name"]: {"error_reduction": r["error_reduction"], "params": r["params"]}
                        for r in doc["effects"]}}


def _loop_task(task: tuple) -> dict:
    return loop_case(*task)


def study(root: Path, seeds, key: str = WORLD, scheduler: str | None = None, workers: int = 0) -> list[dict]:
    """`loop_case` per seed, each a Dask task (`epsrig.scale`: a local cluster of `workers`
    processes, 0 all cores, 1 none; or the cluster at `scheduler`): the rows in the order of
    `seeds`, as a serial run gives them; a seed that fails is reported and left out."""
    from epsrig.config import config_path
    from epsrig.scale import Failed, run_cases
    from estimator.params import load_params

    params = load_params(config_path("eps.toml"))
    case = cases()[key]
    seeds = list(seeds)

    def show(i: int, r) -> None:
        if isinstance(r, Failed):
            print(r.case, "not measured:", r.error, flush=True)
        else:
            print(key, seeds[i], r["verdict"], r["experiments"], r["best"][:2], f"{r['seconds']:.0f} s", flush=True)

    done = run_cases(_loop_task, [(key, case, s, Path(root), params) for s in seeds],
                     names=[f"{key} seed {s}" for s in seeds], scheduler=scheduler, workers=workers,
                     desc="investigate study", unit="seed", each=show)
    return [r for r in done if not isinstance(r, Failed)]


def run(quick: bool = False, scheduler: str | None = None, workers: int = 0) -> dict:
    root = Path(os.environ.get("EPSRIG_STUDY_LOGS", Path(tempfile.gettempdir()) / "epsrig-diagnose-study"))
    root.mkdir(parents=True, exist_ok=True)
    rows = study(root, range(SEEDS_QUICK if quick else SEEDS_FULL), scheduler=scheduler, workers=workers)
    if os.environ.get("EPSRIG_STUDY_OUT"):
        Path(os.environ["EPSRIG_STUDY_OUT"]).write_text(json.dumps(rows, indent=1, default=str))
    hits = sum(r["hit"] for r in rows)
    return {f"investigate_study.{WORLD}.none_after_experiments": {
        "value": hits, "unit": f"hits of {len(rows)}", "peer": f">= {NEED * 20:.0f}/20 none",
        "ratio": hits / max(len(rows), 1)}}


if __name__ == "__main__":
    # python -m benchmarks.bench_investigate_study ROOT [FIRST_SEED N_SEEDS] [--workers N | --scheduler ADDRESS]
    # (--workers 1: serial, in this process)
    import sys

    a = sys.argv[1:]
    workers = int(a.pop(a.index("--workers") + 1)) if "--workers" in a else 0
    scheduler = a.pop(a.index("--scheduler") + 1) if "--scheduler" in a else None
    first, n = (int(a[1]), int(a[2])) if len(a) > 2 else (0, SEEDS_FULL)
    out = study(Path(a[0]), range(first, first + n), scheduler=scheduler, workers=workers)
    print(json.dumps({"hits": sum(r["hit"] for r in out), "of": len(out),
                      "named": {r["seed"]: r["named"] for r in out if r["named"]}}))
