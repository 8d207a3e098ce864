"""Simulated worlds of the diagnosis study: which hidden effect, which mismatch variants, which runs.

A case is a set of `rig.sim` overrides plus the runs a user would make on that rig (a short
preload-id and a 0-4 Hz sine sweep, as in the README, and the separating experiment where one
exists). Logs are made once per (case, seed) on the signal-level simulated rig (`run_procedure` with
`rig="sim-direct"`: the same plant and decoded signals as the protocol rig, no frames to encode) and
cached by file name under a folder, so a study and the tests reuse them.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from rig.sim.mismatch_config import MISMATCH_NAMES
from rig.sim.offform_config import OFFFORM_NAMES

#: what a lab engineer runs first: the preload-id grid at three preloads of one sign and the paper's
#: five speeds (one repetition, ~1.3 min of rig time) and the default 30 s sweep. Shorter runs
#: leave the diagnosis too few independent samples to name an effect against the mismatch world's
#: structure (measured: with a 3 x 2 grid and an 8 s sweep 3 of 9 effects were named, 7 of 9 with
#: these). One load sign, not the procedure default's two, for the study with config/eps.toml as
#: the params: the gross-sliding rows rest on its sigma0, and with both signs the mismatch world's
#: softer bristles under the doubled q3 load friction leave presliding rows in the fit (3 of 9
#: named). The fitted-params protocol (`bench_diagnose_study --fitted`) uses both signs.
PRELOAD = {"preloads": [0.0, 1500.0, 3000.0], "omega_rot": [2.0, 5.0, 10.0, 20.0, 40.0], "reps": 1}
SWEEP: dict = {}
#: the procedure's default preloads (both signs), for the fitted-params protocol of the study
PRELOADS_BOTH = [-3000.0, -1500.0, 0.0, 1500.0, 3000.0]
#: the short pair of the tests and the after-the-experiments study (`quick=True`): 3 x 2 grid, 8 s sweep
PRELOAD_QUICK = {"preloads": [0.0, 1500.0, 3000.0], "omega_rot": [5.0, 20.0], "reps": 1,
                 "t_settle": 0.2, "t_measure": 0.4, "t_return": 1.0}
SWEEP_QUICK = {"T_sweep": 8.0, "t_fade": 0.5, "t_pre": 0.5, "t_post": 0.5}
#: the separating experiment for the Stribeck rise: closed-loop speed control below 5 rad/s
LOW_SPEED = {"preloads": [0.0, 2000.0], "omega_rot": [0.5, 1.0, 2.0, 4.0], "t_measure": 0.6,
             "t_return": 1.0}

E = "rig.sim.effects"
M = "rig.sim.mismatch"
O = "rig.sim.offform"
ALL = f'{M}.preset="all"'


@dataclass(frozen=True)
class Case:
    """One world: `sets` (rig --set strings), preload-id changes `pre`, extra runs, and the effects a
    right diagnosis names (empty: none)."""

    sets: tuple[str, ...]
    expect: tuple[str, ...] = ()
    pre: dict = field(default_factory=dict)
    extra: tuple[tuple[str, dict], ...] = ()
    #: the hidden effects' sizes as a multiple of the rig config's (`SIZE_KEY`); part of the logs' names
    size: float = 1.0

    def without_effects(self) -> Case:
        """The same world, grid and runs with the hidden effects (and off-form truths) off: the
        no-effect floor of a case."""
        keep = tuple(s for s in self.sets if not s.startswith((f"{E}.", f"{O}.")))
        return Case(keep, (), self.pre, self.extra)


#: hidden effect -> (rig --set strings, preload-id changes, extra runs) that make it observable
EFFECT_SETS: dict[str, tuple[tuple[str, ...], dict, tuple]] = {
    "stribeck": ((f"{E}.stribeck.enabled=true",), {"omega_rot": [1.0, 2.0, 5.0, 20.0]},
                 (("low-speed-grid", LOW_SPEED),)),
    "position_friction": ((f"{E}.position_friction.enabled=true",), {"omega_rot": [5.0, 40.0], "t_measure": 1.5}, ()),
    # the ripple leaves the low speeds' windows unsteady (fit friction rejects them): two fast speeds stay
    "rotor_angle_ripple": ((f"{E}.rotor_angle_ripple.enabled=true",), {"omega_rot": [2.0, 5.0, 20.0, 40.0]}, ()),
    "signal_delay": ((f"{E}.signal_delay.enabled=true",), {}, ()),
    "friction_drift": ((f"{E}.friction_drift.enabled=true", "rig.sim.temperature.C_th=60",
                        "rig.sim.temperature.temp_initial=60"), {}, ()),
    "load_quadratic": ((f"{E}.load_quadratic.enabled=true",), {}, ()),
    "inertia_error": ((f"{E}.inertia_error.enabled=true",), {}, ()),
    # the 2-mass reduction has no tie-rod joint, so no lash: the rest of the mismatch world stays on
    "backlash": ((f"{E}.backlash.enabled=true", f"{M}.two_mass.enabled=false"), {},
                 (("centre-reversal", {}),)),
    "torque_offset": ((f"{E}.torque_offset.enabled=true",), {}, ()),
}
#: the parameter that sets each hidden effect's size (`effect_case(..., size=K)` multiplies it)
SIZE_KEY = {"stribeck": "rise", "position_friction": "dT_end", "rotor_angle_ripple": "amplitude",
            "signal_delay": "delay", "friction_drift": "alpha", "load_quadratic": "dT_ref",
            "inertia_error": "ratio", "backlash": "lash", "torque_offset": "offset"}
PAIRS = (("inertia_error", "rotor_angle_ripple"), ("signal_delay", "friction_drift"),
         ("position_friction", "load_quadratic"))


#: off-form truth (rig/sim/offform_config.py) -> the library term a right diagnosis names ("": none);
#: the physics of each choice is argued in docs/explanation/off-form-truths.md
CLOSEST_TERM: dict[str, str] = {
    "stribeck_stretched": "stribeck", "ripple_fractional": "rotor_angle_ripple", "torque_lowpass": "signal_delay",
    "load_sublinear": "load_quadratic", "viscous_temperature": "friction_drift", "hysteretic_joint": "backlash",
    "mesh_friction": "position_friction"}
#: what a truth needs besides `enabled` to show: a temperature that changes during every run (the
#: friction_drift case's thermal time constant R_th C_th = 30 s, warming from 25 towards 60 degC where
#: that case cools), and the 5-mass chain's tie-rod joint for the joint law
OFFFORM_SETS: dict[str, tuple[str, ...]] = {
    "viscous_temperature": ("rig.sim.temperature.C_th=60", "rig.sim.temperature.temp_ambient=60"),
    "hysteretic_joint": (f"{M}.two_mass.enabled=false",)}
#: seeds per off-form case in the study (the variants' way: one world, the noise varied)
OFFFORM_SEEDS = 10


def offform_case(name: str) -> Case:
    """The mismatch world with the off-form truth `name` on, the runs that excite its closest library
    term (that term's preload-id changes and separating experiment), that term expected."""
    term = CLOSEST_TERM[name]
    _, pre, extra = EFFECT_SETS[term] if term else ((), {}, ())
    return Case((ALL, f"{O}.{name}.enabled=true", *OFFFORM_SETS.get(name, ())), (term,) if term else (), dict(pre),
                tuple(extra))


def variant_case(name: str) -> Case:
    """One mismatch variant on, no hidden effect."""
    return Case((f"{M}.{name}.enabled=true",))


def _size_set(name: str, size: float) -> str:
    from rig.sim.config import load_sim_config

    key = SIZE_KEY[name]
    return f"{E}.{name}.{key}={round(size * getattr(getattr(load_sim_config().effects, name), key), 12)!r}"


def effect_case(names: tuple[str, ...], mismatch: bool = True, size: float = 1.0) -> Case:
    """The world with the hidden effects `names` on; `size`: their sizes times the rig config's."""
    sets: list[str] = [ALL] if mismatch else []
    pre: dict = {}
    extra: list = []
    for n in names:
        s, p, x = EFFECT_SETS[n]
        sets += [v for v in s if v not in sets] + ([_size_set(n, size)] if size != 1.0 else [])
        for k, v in p.items():  # merge the preload grids of several effects
            pre[k] = sorted(set(pre.get(k, [])) | set(v)) if isinstance(v, list) else max(pre.get(k, 0), v)
        extra += [e for e in x if e not in extra]
    return Case(tuple(sets), tuple(names), pre, tuple(extra), size)


def cases(size: float = 1.0) -> dict[str, Case]:
    """Every world of the study; `size`: the hidden effects' sizes times the rig config's."""
    out = {f"variant:{v}": variant_case(v) for v in MISMATCH_NAMES}
    out["variant:all"] = Case((ALL,))
    out.update({f"effect:{e}": effect_case((e,), size=size) for e in EFFECT_SETS})
    out.update({f"pair:{a}+{b}": effect_case((a, b), size=size) for a, b in PAIRS})
    # truths next to the library's shapes: does the diagnosis name the closest term (or none)?
    out.update({f"offform:{n}": offform_case(n) for n in OFFFORM_NAMES})
    # the matched plant (no mismatch): the upper bound of what the diagnosis can do
    out["matched:none"] = Case(())
    out.update({f"matched:{e}": effect_case((e,), mismatch=False) for e in EFFECT_SETS})
    return out


def run_sets(d: dict) -> list[str]:
    """A procedure parameter dict as `--set KEY=VALUE` strings (JSON values)."""
    return [f"{k}={json.dumps(v)}" for k, v in sorted(d.items())]


def case_tag(key: str, quick: bool = False, both_signs: bool = False, size: float = 1.0) -> str:
    """The file-name stem of a case's logs (`case_logs`)."""
    return (key.replace(":", "-").replace("+", "-") + ("-quick" if quick else "") + ("-both" if both_signs else "")
            + (f"-x{size:g}" if size != 1.0 else ""))


def make_log(path: Path, proc: str, sets: list[str], what: str) -> Path:
    """Run `proc` on the signal-level simulated rig into `path` unless it exists (a cache by name);
    `what` names the run in an error."""
    from procedures.session import run_procedure

    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.part.mcap")  # two processes may make the same log
        res = run_procedure(proc, sets=sets, path=tmp, live=False, progress=False, estimator=False,
                            rig="sim-direct")
        if not res.completed:
            raise RuntimeError(f"{what} {proc}: {res.reason}")
        tmp.rename(path)
    return path


def preload_grid(case: Case, quick: bool = False, both_signs: bool = False) -> dict:
    """The case's preload-id parameters: the standard (or `quick`) grid with the case's changes, at
    PRELOADS_BOTH when `both_signs`."""
    return {**(PRELOAD_QUICK if quick else PRELOAD), **case.pre, **({"preloads": PRELOADS_BOTH} if both_signs else {})}


def case_logs(key: str, case: Case, seed: int, root: Path, quick: bool = False, only: str | None = None,
              both_signs: bool = False) -> list[Path]:
    """The case's logs for one seed (made if not in `root`); `quick`: the short pair; `only`: just the
    run of this procedure (a held-out log); `both_signs`: the preload-id at PRELOADS_BOTH."""
    runs = [("preload-id", preload_grid(case, quick, both_signs)), ("sine-sweep", SWEEP_QUICK if quick else SWEEP),
            *case.extra]
    tag = case_tag(key, quick, both_signs, case.size)
    return [make_log(Path(root) / f"{tag}-s{seed}-{proc}.mcap", proc, run_sets(kw) + [f"seed={seed}", *case.sets],
                     f"{key} seed {seed}")
            for proc, kw in runs if only is None or proc == only]


def run_cli(*args) -> dict:
    """`epsrig ARGS --json` in-process, its JSON document (RuntimeError on a non-zero exit)."""
    import contextlib
    import io

    from epsrig.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        code = main([*map(str, args), "--json"])
    if code != 0:
        raise RuntimeError(f"epsrig {' '.join(map(str, args))}: exit {code}")
    return json.loads(buf.getvalue())


if __name__ == "__main__":  # make the logs in the background: python -m benchmarks.study_worlds ROOT SEEDS
    import sys

    root = Path(sys.argv[1])
    root.mkdir(parents=True, exist_ok=True)
    seeds = range(int(sys.argv[2]) if len(sys.argv) > 2 else 20)
    cs = {k: v for k, v in cases().items() if k.startswith(sys.argv[3])} if len(sys.argv) > 3 else cases()
    order = [k for k in cs if not k.startswith("variant")] + [k for k in cs if k.startswith("variant")]
    for s in seeds:
        for k in order:
            if s > 0 and not k.startswith("variant") and not (k.startswith("offform:") and s < OFFFORM_SEEDS):
                continue
            print(k, s, [p.name for p in case_logs(k, cs[k], s, root)], flush=True)
