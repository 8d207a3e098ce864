"""The experiment that tells what the logs cannot: per unexcited effect and ambiguous group of
`experiment_design`, the procedure and its parameters (`EXPERIMENTS`), merged into one run per
procedure and written as an `epsrig run` line to paste.

The low-speed grid holds its speed in closed loop on `omega_rot`; its default bandwidth (40 Hz)
is set for the rig's usual loop delay (LSG_LOOP_DELAY: ECU speed filter, one tick, motor delay and
lag). When the diagnosis names `signal_delay` with `omega_rot` late by d, the loop has d more delay,
and at 40 Hz it oscillates (measured with 4 ms on the simulated mismatch world: 31 rad/s RMS speed
error; 20 Hz held). The suggestion then lowers the bandwidth to keep the crossover's phase lag,
f_c = 40 Hz * LSG_LOOP_DELAY / (LSG_LOOP_DELAY + d), 21 Hz for 4 ms.
"""

from __future__ import annotations

import shlex

#: what each group of eq. (3) gains is called in `ambiguous`
BASE_GROUPS = {"k0": ("k0_pos", "k0_neg"), "kw": ("kw_pos", "kw_neg"), "kr": ("kr_pos", "kr_neg")}

#: procedure, parameters (the `--set` values, as the CLI takes them), quick variant (simulated rig;
#: None: none that still excites the effect)
EXPERIMENTS: dict[str, tuple[str, dict[str, str], dict[str, str] | None]] = {
    "stribeck": ("low-speed-grid", {},
                 {"preloads": "[0.0, 1500.0, 3000.0]", "omega_rot": "[0.4, 0.8, 1.5, 3.0]",
                  "t_measure": "0.5", "t_return": "1.0"}),
    "backlash": ("centre-reversal", {}, {"n_cycles": "2", "t_hold": "0.8"}),
    "torque_gain": ("preload-id", {"preloads": "[-3000.0, -1500.0, 0.0, 1500.0, 3000.0]", "order": "random"},
                    {"preloads": "[-3000.0, 0.0, 3000.0]", "omega_rot": "[5.0, 20.0]", "order": "random",
                     "reps": "1", "t_settle": "0.2", "t_measure": "0.4", "t_return": "1.0"}),
    "friction_drift": ("preload-id", {"order": "random"},
                       {"preloads": "[0.0, 1500.0, 3000.0]", "omega_rot": "[5.0, 20.0]", "order": "random",
                        "reps": "1", "t_settle": "0.2", "t_measure": "0.4", "t_return": "1.0"}),
    "torque_offset": ("preload-id", {"t_zero": "1.0"},
                      {"preloads": "[0.0, 3000.0]", "omega_rot": "[5.0]", "t_zero": "1.0", "reps": "1",
                       "t_measure": "0.4", "t_return": "1.0"}),
    # long strokes cannot be made short: no quick variant (a quick investigation lists it, runs none)
    "position_friction": ("preload-id", {"omega_rot": "[5.0, 40.0]", "t_measure": "1.5"}, None),
    "load_quadratic": ("preload-id", {}, {"preloads": "[0.0, 750.0, 1500.0, 2250.0, 3000.0]",
                                          "omega_rot": "[5.0, 20.0]", "reps": "1", "t_measure": "0.4",
                                          "t_return": "1.0"}),
    "rotor_angle_ripple": ("preload-id", {"omega_rot": "[2.0, 5.0, 20.0]"},
                           {"preloads": "[0.0, 1500.0]", "omega_rot": "[2.0, 5.0, 20.0]", "reps": "1",
                            "t_measure": "0.4", "t_return": "1.0"}),
    "inertia_error": ("sine-sweep", {}, {"T_sweep": "8.0", "t_fade": "0.5", "t_pre": "0.5", "t_post": "0.5"}),
    "signal_delay": ("sine-sweep", {}, {"T_sweep": "8.0", "t_fade": "0.5", "t_pre": "0.5", "t_post": "0.5"}),
}

def command(procedure: str, params: dict[str, str], rig: str = "sim") -> str:
    """The `epsrig run` line of a suggestion (values quoted for a POSIX shell)."""
    sets = " ".join(f"--set {shlex.quote(f'{k}={v}')}" for k, v in params.items())
    return f"epsrig run {procedure} --rig {shlex.quote(rig)}" + (f" {sets}" if sets else "")


#: effects whose experiment breaks their confound with the eq. (3) gains by design (a second load
#: sign, a random schedule, the zero check, low speeds, force reversals at rest); for the others
#: (e.g. load_quadratic against kr: F^2 against |F| stay collinear on any load grid) only more data helps
#: unexcited effects no procedure excites: no procedure heats the gear, so a small temperature span
#: needs a longer or warmer session (a random schedule still separates drift from the preload order)
NO_PROCEDURE_EXCITES = {"friction_drift"}
BREAKS_CONFOUND = {"torque_gain", "friction_drift", "torque_offset", "stribeck", "backlash"}
#: effects whose experiment breaks their confound with any other effect: a random schedule makes the
#: time (and the temperature) independent of every regressor that follows the schedule (the load
#: of load_quadratic as much as kr's)
BREAKS_ANY = {"friction_drift"}


def next_experiments(unexcited: list[dict], ambiguous: list[dict], rig: str = "sim",
                     quick: bool = False, rows: list[dict] | None = None) -> list[dict]:
    """One suggestion per procedure (the parameters of its effects merged), with every effect it
    separates; first the ones that separate the candidates removing most of the held-out error
    (`rows`: diagnose's effects)."""
    why: dict[str, list[str]] = {}
    sep: dict[str, set[str]] = {}
    lacking = {u["effect"] for u in unexcited}
    for u in unexcited:
        if u["effect"] in NO_PROCEDURE_EXCITES:
            continue
        why.setdefault(u["effect"], []).append(u["figure"])
        sep.setdefault(u["effect"], set()).add(u["effect"])
    for g in ambiguous:
        base = [m for m in g["effects"] if m in BASE_GROUPS]
        for e in g["effects"]:
            if e not in EXPERIMENTS or not ((base and e in BREAKS_CONFOUND) or e in lacking or e in BREAKS_ANY):
                continue
            why.setdefault(e, []).append(g["reason"])
            sep.setdefault(e, set()).update(base + [e] if base else g["effects"])
    out: dict[str, dict] = {}
    for e in sorted(why):
        proc, full, short = EXPERIMENTS[e]
        if quick and short is None:
            continue
        s = out.setdefault(proc, {"procedure": proc, "params": {}, "separates": [], "why": []})
        s["params"] = merge_params(s["params"], short if quick else full)
        s["separates"] = sorted(set(s["separates"]) | sep[e])
        s["why"] += [w for w in why[e] if w not in s["why"]]
    bw = lsg_bandwidth(rows or []) if "low-speed-grid" in out else None
    if bw is not None:
        s = out["low-speed-grid"]
        s["params"] = {**s["params"], "bandwidth": f"{bw:g}"}
        s["why"].append(f"omega_rot is late (signal_delay): the speed loop at {bw:g} Hz keeps the default's "
                        "phase lag at its crossover")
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


#: the low-speed grid's default speed-loop bandwidth and the loop delay it is set for
#: (procedures/low_speed_grid.py: ECU speed filter 2 ms, one tick, motor delay 0.5 ms and lag 1.5 ms)
LSG_BANDWIDTH = 40.0      # Hz
LSG_LOOP_DELAY = 4.5e-3   # s
LATE_MIN = 1e-3           # s    a named late omega_rot below this leaves the bandwidth as it is


def lsg_bandwidth(rows: list[dict]) -> float | None:
    """The low-speed grid's bandwidth for a named `signal_delay` with `omega_rot` its late signal
    (module docstring); None: the default holds."""
    row = next((r for r in rows if r["name"] == "signal_delay" and r.get("named")), None)
    d = float((row or {}).get("params", {}).get("d_omega_rot", 0.0))
    if row is None or d < LATE_MIN or d < max(row["params"].values()):
        return None
    return round(LSG_BANDWIDTH * LSG_LOOP_DELAY / (LSG_LOOP_DELAY + d))
