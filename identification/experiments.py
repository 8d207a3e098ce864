"""The experiment that tells what the logs cannot: per unexcited effect and ambiguous group of
`experiment_design`, the run its effect says excites or separates it (`Effect.experiment` and the
flags `breaks_confound`, `breaks_any`, `no_procedure_excites`), merged into one run per procedure
and written as an `epsrig run` line to paste. An effect the diagnosis named may change a suggested
run (`Effect.experiment_changes`: a late omega_rot lowers the low-speed grid's speed-loop bandwidth).
The effects are the built-in ones, the torque-gain error and a user's effect files alike.
"""

from __future__ import annotations

import shlex

from estimator.effects import ADVISED, Effect
from estimator.effects.builtin import lsg_bandwidth  # noqa: F401 - re-exported: the procedure tests run its bandwidth

#: what each group of eq. (3) gains is called in `ambiguous`
BASE_GROUPS = {"k0": ("k0_pos", "k0_neg"), "kw": ("kw_pos", "kw_neg"), "kr": ("kr_pos", "kr_neg")}


def advised(lib: dict[str, Effect] | None = None) -> dict[str, Effect]:
    """The effects diagnose advises on, by name, in the order it reports them: the built-in ones and
    the torque-gain error (`ADVISED`), then the others of `lib` (a user's effect files)."""
    out = {e.name: e for e in ADVISED}
    out.update({n: e for n, e in (lib or {}).items() if n not in out})
    return out


#: the built-in effects' runs by name: procedure, parameters (the `--set` values, as the CLI takes
#: them), quick variant (simulated rig; None: none that still excites the effect)
EXPERIMENTS: dict[str, tuple[str, dict[str, str], dict[str, str] | None]] = {
    e.name: (e.experiment.procedure, e.experiment.params, e.experiment.quick) for e in ADVISED if e.experiment}


def command(procedure: str, params: dict[str, str], rig: str = "sim") -> str:
    """The `epsrig run` line of a suggestion (values quoted for a POSIX shell)."""
    sets = " ".join(f"--set {shlex.quote(f'{k}={v}')}" for k, v in params.items())
    return f"epsrig run {procedure} --rig {shlex.quote(rig)}" + (f" {sets}" if sets else "")


def next_experiments(unexcited: list[dict], ambiguous: list[dict], rig: str = "sim",
                     quick: bool = False, rows: list[dict] | None = None,
                     lib: dict[str, Effect] | None = None) -> list[dict]:
    """One suggestion per procedure (the parameters of its effects merged), with every effect it
    separates; first the ones that separate the candidates removing most of the held-out error
    (`rows`: diagnose's effects). `lib`: the effects diagnose used (default: the built-in ones)."""
    eff = advised(lib)
    why: dict[str, list[str]] = {}
    sep: dict[str, set[str]] = {}
    lacking = {u["effect"] for u in unexcited}
    runs = {n for n, e in eff.items() if e.experiment is not None}
    for u in unexcited:
        if u["effect"] not in runs or eff[u["effect"]].no_procedure_excites:
            continue
        why.setdefault(u["effect"], []).append(u["figure"])
        sep.setdefault(u["effect"], set()).add(u["effect"])
    for g in ambiguous:
        base = [m for m in g["effects"] if m in BASE_GROUPS]
        for e in g["effects"]:
            if e not in runs or not ((base and eff[e].breaks_confound) or e in lacking or eff[e].breaks_any):
                continue
            why.setdefault(e, []).append(g["reason"])
            sep.setdefault(e, set()).update(base + [e] if base else g["effects"])
    out: dict[str, dict] = {}
    for e in sorted(why):
        x = eff[e].experiment
        if quick and x.quick is None:
            continue
        s = out.setdefault(x.procedure, {"procedure": x.procedure, "params": {}, "separates": [], "why": []})
        s["params"] = merge_params(s["params"], x.quick if quick else x.params)
        s["separates"] = sorted(set(s["separates"]) | sep[e])
        s["why"] += [w for w in why[e] if w not in s["why"]]
    named = [r for r in rows or [] if r.get("named") and r["name"] in eff]
    for s in out.values():
        for r in named:
            change = eff[r["name"]].experiment_changes(s["procedure"], r)
            if change is not None:
                s["params"] = {**s["params"], **change[0]}
                s["why"].append(change[1])
    red = {r["name"]: max(r["error_reduction"], 0.0) for r in rows or []}
    res = sorted(out.values(), key=lambda s: -max(red.get(e, 0.0) for e in s["separates"]))
    for s in res:
        s["why"] = "; ".join(s["why"])
        s["command"] = command(s["procedure"], s["params"], rig)
    return res


def merge_params(a: dict[str, str], b: dict[str, str]) -> dict[str, str]:
    """One run of a procedure that does what two suggestions ask: lists (preloads, speeds) united,
    numbers (durations, repetitions) the larger, `order = random` over `given`."""
    import json

    out = dict(a)
    for k, v in b.items():
        if k not in out or out[k] == v:
            out[k] = v
        elif v.startswith("["):
            out[k] = json.dumps(sorted(set(json.loads(out[k])) | set(json.loads(v))))
        else:
            try:
                out[k] = v if float(v) > float(out[k]) else out[k]
            except ValueError:
                out[k] = "random" if "random" in (v, out[k]) else v
    return out
