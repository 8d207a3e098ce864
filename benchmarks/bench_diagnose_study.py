"""Diagnosis study: hits out of seeds per mismatch variant (verdict none), per hidden effect with the
mismatch world on (named right), for the direction-dependent friction (none, pointer at F_r), for
the three pairs (both named) and per off-form truth (its closest library term named, of
`OFFFORM_SEEDS` seeds, no more than `--seeds`).

Logs come from `benchmarks.study_worlds` (signal-level simulated rig, fixed seeds), cached under
$EPSRIG_STUDY_LOGS (default: a folder in the system temp dir), so a second run only diagnoses.
`--quick`: 2 seeds per variant. Details per case go to $EPSRIG_STUDY_OUT (JSON) when set.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

from benchmarks.study_worlds import OFFFORM_SEEDS, Case, case_logs, case_tag, cases, run_cli

SEEDS_FULL = 20
SEEDS_QUICK = 2
#: acceptance: hits needed (of the seeds / cases)
NEED_VARIANT = 19 / 20


def diagnose_case(paths: list[Path], params=None) -> dict:
    """What `epsrig diagnose` decides on these logs with `params` (default: config/eps.toml, the
    paper's numbers, which `diagnose` refits as its baseline): the forward selection and the lash
    test (`experiment_design.named`)."""
    from epsrig.app import diagnose_data
    from identification.effect_data import prepare_log

    if params is None:
        from epsrig.config import config_path
        from estimator.params import load_params

        params = load_params(config_path("eps.toml"))
    logs = [prepare_log(p, params) for p in paths]
    t0 = time.perf_counter()
    res = diagnose_data(logs, params)
    doc, named = res.to_json(), res.named
    pt = doc.get("pointer") or {}
    return {"verdict": named[0] if named else "none", "named": named, "seconds": time.perf_counter() - t0,
            # the pointer's claim (sign(F_r) when the load-direction test comes first), else its best signal
            "top_signal": pt.get("signal") if pt.get("structure") else (pt.get("ranking") or [{}])[0].get("signal"),
            "beyond_signal": (pt.get("beyond") or {}).get("signal"),
            "then_signals": [r["signal"] for r in pt.get("then") or []],
            "inclusion": (doc.get("support") or {}).get("inclusion", {}),
            "next": [(x["procedure"], x["params"]) for x in doc["next_experiments"]],
            "best": [(r["name"], round(r["error_reduction"], 3), round(r["p_value"], 5), r["why_not"])
                     for r in doc["effects"][:3]],
            # what a naming rule needs to be judged on these runs without running them again
            "rows": _figures([{"name": r["name"], "rms_removed": r["rms_removed"], "t": r["t"], "p_value": r["p_value"],
                               "batches": r["by_kind"][r["evidence"]].get("batches"), "evidence": r["evidence"],
                               "params": r["params"], "rack_force": r.get("rack_force")} for r in doc["effects"][:4]]),
            "load_direction": _figures(doc.get("load_direction"))}


def _figures(x):
    """x with its floats to 4 significant digits and NaN as None: figures two runs of a study compare
    equal on (a BLAS that sums in another order changes the last bits; NaN equals nothing)."""
    if isinstance(x, dict):
        return {k: _figures(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_figures(v) for v in x]
    if isinstance(x, float):
        return None if x != x else float(f"{x:.4g}")
    return x


def fitted_params(paths: list[Path]):
    """The params a user gets from the case's own runs: `fit friction` on the preload-id, then `fit
    lugre` on the sweep (the fitted-params protocol); written next to the logs."""
    from estimator.params import load_params

    f = paths[0].with_name(paths[0].name.replace("-preload-id.mcap", "-friction.toml"))
    out = paths[0].with_name(paths[0].name.replace("-preload-id.mcap", "-params.toml"))
    if not out.exists():
        run_cli("fit", "friction", paths[0], "--out", f)
        run_cli("fit", "lugre", paths[1], "--params", f, "--out", out)
    return load_params(out)


def hit(key: str, case: Case, res: dict) -> bool:
    """Right: verdict none (and the pointer at the load's sign for the direction-dependent friction);
    one hidden effect: it is named first; a pair: both are named. `exact` (in the rows) also asks
    that nothing else is named."""
    if key == "variant:quadrant_friction":
        return res["verdict"] == "none" and res["top_signal"] in ("F_r", "sign(F_r)")
    if not case.expect:
        return res["verdict"] == "none"
    if len(case.expect) == 1:
        return res["verdict"] == case.expect[0]
    return set(case.expect) <= set(res["named"])


def measure_case(task: tuple) -> dict:
    """One (case, seed) of the study: its logs (made if missing), the params, the decision (and with
    `loop` the suggested experiments and the decision on all logs). A task of `study`."""
    key, case, s, root, fitted, both, loop, short = task
    paths = case_logs(key, case, s, root, quick=short, both_signs=both)
    P = fitted_params(paths) if fitted else None
    res = diagnose_case(paths, P)
    if loop:  # the suggested experiments, then the decision on all logs (the params stay)
        from benchmarks.bench_investigate_study import experiment_log

        tag = case_tag(key, short, both_signs=both, size=case.size)
        xs = [experiment_log(tag, case, s, root, proc, kw) for proc, kw in res["next"]]
        res = {**diagnose_case(paths + xs, P), "named_pair": res["named"],
               "experiments": [proc for proc, _ in res["next"]]}
    res["seed"] = s
    res["hit"] = hit(key, case, res)
    res["exact"] = res["hit"] and set(res["named"]) <= set(case.expect)
    return res


def study(root: Path, seeds_variant: int, only: str = "", existing: bool = False, fitted: bool = False,
          both_signs: bool | None = None, size: float = 1.0, loop: bool = False, scheduler: str | None = None,
          workers: int = 0, short: bool = False) -> dict:
    """`fitted`: the fitted-params protocol (params from `fit friction` + `fit lugre` on the case's
    runs, preloads of both signs unless `both_signs` is False) instead of one-sign preloads and
    config/eps.toml; `size`: the hidden effects' sizes times the rig config's; `loop`: run the
    experiments the first decision suggests (`next_experiments`, full settings) and decide again on
    all logs, as `epsrig investigate` does; `short`: the short pair of the tests (study_worlds
    PRELOAD_QUICK, SWEEP_QUICK) instead of the study's runs. Each (case, seed) is a Dask task (`epsrig.scale`: a
    local cluster of `workers` processes, 0 all cores, 1 none; or the cluster at `scheduler`); the
    result is the serial one, in its order, and a case that fails is reported, not measured."""
    from epsrig.scale import Failed, run_cases

    both = fitted if both_signs is None else both_signs
    tasks = []
    for key, case in cases(size).items():
        if only and not key.startswith(only):
            continue
        n = (seeds_variant if key.startswith("variant") or key == "matched:none"
             else min(seeds_variant, OFFFORM_SEEDS) if key.startswith("offform:") else 1)
        for s in range(n):
            if existing and not (Path(root) / f"{case_tag(key, short, both, case.size)}-s{s}-sine-sweep.mcap").exists():
                continue
            tasks.append((key, case, s, Path(root), fitted, both, loop, short))

    def show(i: int, res) -> None:
        if isinstance(res, Failed):  # a fit that refuses these logs, a run that faulted: not measured
            print(res.case, "not measured:", res.error, flush=True)
            return
        supported = [k for k, v in res.get("inclusion", {}).items() if v >= 0.5]
        print(tasks[i][0], res["seed"], res.get("experiments"), res["verdict"], res["named"], res["top_signal"],
              res["hit"], res["exact"], res["best"][:2], "supported:", supported, flush=True)

    done = run_cases(measure_case, tasks, names=[f"{t[0]} seed {t[2]}" for t in tasks], scheduler=scheduler,
                     workers=workers, desc="diagnose study", each=show)
    out: dict = {}
    for (key, *_), res in zip(tasks, done, strict=True):
        if isinstance(res, Failed):
            continue
        r = out.setdefault(key, {"hits": 0, "exact": 0, "of": 0, "runs": []})
        r["hits"] += res["hit"]
        r["exact"] += res["exact"]
        r["of"] += 1
        r["runs"].append(res)
    return out


def without_times(res: dict) -> dict:
    """`res` (a `study` result) with each run's `seconds` taken out (in place): the time a decision
    took is not one of its figures, so two runs of a study compare equal on what they decided."""
    for r in res.values():
        for row in r["runs"]:
            row.pop("seconds", None)
    return res


def run(quick: bool = False, scheduler: str | None = None, workers: int = 0) -> dict:
    root = Path(os.environ.get("EPSRIG_STUDY_LOGS", Path(tempfile.gettempdir()) / "epsrig-diagnose-study"))
    root.mkdir(parents=True, exist_ok=True)
    res = study(root, SEEDS_QUICK if quick else SEEDS_FULL, scheduler=scheduler, workers=workers)
    if os.environ.get("EPSRIG_STUDY_OUT"):
        Path(os.environ["EPSRIG_STUDY_OUT"]).write_text(json.dumps(res, indent=1, default=str))
    out = {}
    for key, r in res.items():
        target = "19/20 none" if key.startswith("variant") else "right"
        out[f"diagnose_study.{key}"] = {"value": r["hits"], "unit": f"hits of {r['of']}", "peer": target,
                                        "ratio": r["hits"] / r["of"]}
    eff = [r for k, r in res.items() if k.startswith("effect:")]
    out["diagnose_study.effects_named_right"] = {"value": sum(r["hits"] for r in eff), "unit": f"of {len(eff)}",
                                                 "peer": ">= 7 of 9", "ratio": sum(r["hits"] for r in eff) / max(len(eff), 1)}
    off = [r for k, r in res.items() if k.startswith("offform:")]
    out["diagnose_study.offform_closest_named"] = {"value": sum(r["hits"] for r in off),
                                                   "unit": f"of {sum(r['of'] for r in off)}", "peer": "report",
                                                   "ratio": sum(r["hits"] for r in off) / max(sum(r["of"] for r in off), 1)}
    return out


if __name__ == "__main__":
    # python -m benchmarks.bench_diagnose_study ROOT [PREFIX] [--fitted [--one-sign]] [--size K] [--loop]
    # [--make] [--seeds N] [--workers N | --scheduler ADDRESS]: the logs made so far (--make: make the
    # missing ones too); --workers 1: serial, in this process
    import sys

    argv = sys.argv[1:]
    if not [x for x in argv if not x.startswith("--")] or "--help" in argv or "-h" in argv:
        print(__doc__ + "\nusage: python -m benchmarks.bench_diagnose_study ROOT [PREFIX] [--fitted [--one-sign]] "
              "[--size K] [--loop] [--make] [--seeds N] [--workers N | --scheduler ADDRESS]")
        sys.exit(0)

    def opt(name: str, default):
        return type(default)(argv.pop(argv.index(name) + 1)) if name in argv else default

    size = opt("--size", 1.0)
    seeds = opt("--seeds", SEEDS_FULL)
    workers = opt("--workers", 0)
    scheduler = opt("--scheduler", "") or None
    a = [x for x in argv if not x.startswith("--")]
    t0 = time.perf_counter()
    r = study(Path(a[0]), seeds, a[1] if len(a) > 1 else "", existing="--make" not in argv,
              fitted="--fitted" in argv, both_signs=False if "--one-sign" in argv else None, size=size,
              loop="--loop" in argv, scheduler=scheduler, workers=workers)
    if os.environ.get("EPSRIG_STUDY_OUT"):
        Path(os.environ["EPSRIG_STUDY_OUT"]).write_text(json.dumps(r, indent=1, default=str))
    print(json.dumps({k: (v["hits"], v["exact"], v["of"]) for k, v in r.items()}))
    print(f"wall {time.perf_counter() - t0:.1f} s", file=sys.stderr)
