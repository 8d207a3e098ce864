"""The friction's dependence on the direction of the load, as part of the diagnosis baseline.

Eq. (3) has a load term kr |F| per direction of speed: the same for a rack force pushing and pulling.
A real steering gear often differs between the two (the rack is pressed into its yoke for one sign
of the force; the nut's load flank changes), and an error of the motor torque constant shows the
same way: the EPS motor's share of the torque balance has the sign of F, so a gain error g adds
g T_em ~ g' F, a term odd in F. Both are the 4-quadrant friction map (sign omega x sign F).

When the logs hold sliding at both load signs, the diagnosis fits this term with the baseline
(`LOAD_DIRECTION`: extra load coefficients for F < 0, per direction of speed), so structure of this
kind, which no library effect models, does not hide the effects that are tested against the
baseline. Whether the term is needed is tested like a candidate (`diagnose` reports it as
`load_direction`); the fix is a 4-quadrant fit of `fit friction` on a preload-id run with both
preload signs, not a library effect. The signals are ranked on the residual of the baseline
without it; the pointer, when the term is significant, names sign(F_r) first and ranks what is
left beyond it (the residual with the term), so a second structure is not hidden behind it.
"""

from __future__ import annotations

import numpy as np

from estimator.effects import Effect, Param

NAME = "load_direction"
#: sliding rows (blocks of effect_data.BLOCK samples) of each load sign, |F_r| > F_MIN, that make the
#: term identifiable: 100 blocks = 0.8 s of sliding at 1 kHz
MIN_ROWS = 100
F_MIN = 100.0  # N


def _columns(sig, nl):
    neg = (np.nan_to_num(np.asarray(sig["F_r"], float)) < 0.0).astype(float)
    return {"dkr_pos": sig["u_pos"] * sig["abs_F"] * neg, "dkr_neg": sig["u_neg"] * sig["abs_F"] * neg}


LOAD_DIRECTION = Effect(
    name=NAME,
    summary="load term of eq. (3) per sign of the rack force (4-quadrant friction, torque-gain error)",
    doc=__doc__.split("\n\n")[1],
    equation="T_extra = (u+ dkr_pos + u- dkr_neg) |F_r| [F_r < 0]",
    params=[Param("dkr_pos", "Nm/N", 0.0, doc="extra load coefficient for F_r < 0, omega_rot >= 0"),
            Param("dkr_neg", "Nm/N", 0.0, doc="extra load coefficient for F_r < 0, omega_rot < 0")],
    uses=("F_r", "omega_rot"),
    hint="the friction's load term differs between pushing and pulling rack forces",
    columns_fn=_columns,
)


def both_load_signs(logs) -> bool:
    """True when the sliding rows of the logs have both signs of F_r (at least MIN_ROWS each with
    |F_r| > F_MIN): only then is the term identifiable."""
    F = np.concatenate([np.asarray(lg.agg(lg.sig["F_r"]), float) for lg in logs if len(lg.y)])
    F = F[np.isfinite(F)]
    return bool(np.sum(F < -F_MIN) >= MIN_ROWS and np.sum(F > F_MIN) >= MIN_ROWS)


def quadrant_map(values: dict[str, float], omega_max: float, F_max: float) -> dict:
    """The `[friction_map]` table (a 4Q map, `estimator.params.FrictionMap`) of eq. (3) with this term:
    per quadrant k0 + kw |omega| + (kr + dkr [F < 0]) |F|, from the fitted `values` (base names and
    "load_direction.dkr_pos/neg"), sampled on a grid over the fitted data (|omega| <= omega_max,
    |F| <= F_max). The estimator continues a 4Q map with the same quadrant gains outside its grid,
    so the grid adds nothing to eq. (3) per quadrant: it is how the estimator is told to look the
    friction up by the sign of the load."""
    quads = {}
    for q, d, neg in (("q1", "pos", False), ("q2", "neg", False), ("q3", "neg", True), ("q4", "pos", True)):
        dkr = values.get(f"{NAME}.dkr_{d}", 0.0) if neg else 0.0
        quads[q] = {"k0": max(0.0, values[f"k0_{d}"]), "kw": max(0.0, values[f"kw_{d}"]),
                    "kr": max(0.0, values[f"kr_{d}"] + dkr)}
    omega = [0.0, float(omega_max)]
    F = [-float(F_max), 0.0, float(F_max)]

    def level(q: str, w: float, f: float) -> float:
        return quads[q]["k0"] + quads[q]["kw"] * w + quads[q]["kr"] * abs(f)

    return {"omega": omega, "F": F, "quadrants": quads,
            "T_pos": [[level("q4" if f < 0 else "q1", w, f) for f in F] for w in omega],
            "T_neg": [[level("q3" if f < 0 else "q2", w, f) for f in F] for w in omega]}
