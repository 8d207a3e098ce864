"""The flexibility gate can fail for the right reason: an effect that explains the residual through its
regressor but in another shape is not named for the shape it claims.

The truth is a motor's cogging torque as real motors have it: a fundamental of order n and its
second harmonic (the library's ripple has one harmonic). cos(2 n phi) = 2 cos^2(n phi) - 1 is a
function of the library's own regressor cos(n phi), so step functions of the regressors follow it
and the single harmonic does not; with the fundamental alone the single harmonic beats the steps."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from identification.diagnose import diagnose
from identification.effect_data import prepare
from identification.flexibility import free_params, regressor_bases

sys.path.insert(0, str(Path(__file__).parent))
from test_compare_arrays import P, synth  # noqa: E402

ORDER = 7  # periods per revolution of the fundamental (a 14-pole motor); a1 in Nm
A1 = 0.03


def _ripple_row(second: float, seed: int = 5) -> dict:
    def cogging(w, F, phi):
        return A1 * np.sin(ORDER * phi + 0.4) + second * np.cos(2 * ORDER * phi + 0.9)
    lg = prepare(synth(seed=seed, extra=cogging), P, "synth", "preload-id", ecu_delay=0.0)
    d = diagnose([lg], P)
    return d, next(r for r in d.effects if r["name"] == "rotor_angle_ripple")


def test_a_single_harmonic_beats_the_steps_of_its_regressors():
    d, row = _ripple_row(0.0)
    assert d.verdict == "rotor_angle_ripple", d.effects[:2]
    assert row["flexibility"]["beats_steps"] and row["flexibility"]["beats_basis"]


def test_a_second_harmonic_the_effect_lacks_fails_the_gate():
    # the second harmonic at 2/3 of the fundamental: the library's best single order is still ORDER
    # (its amplitude is the larger), and it leaves the harmonic in the residual
    d, row = _ripple_row(0.02)
    assert row["params"]["order"] == ORDER
    assert not row["flexibility"]["beats_steps"]
    assert any("steps of its own regressors" in w for w in row["why_not"]), row["why_not"]
    assert "rotor_angle_ripple" not in d.effects_named


def test_the_steps_have_the_effects_parameters_and_are_zero_where_it_is():
    from estimator.effects import library

    eff = library([])["stribeck"]

    class Lg:  # stribeck's columns: zero above the decay's reach and for the other direction
        sig = {"t": np.arange(4000) * 1e-3, "omega_rot": np.linspace(-20, 20, 4000)}
        sig["u"] = np.sign(sig["omega_rot"])
        sig["u_pos"], sig["u_neg"] = (sig["u"] > 0) * sig["u"], (sig["u"] < 0) * sig["u"]
        sig["abs_omega_slow"] = np.abs(sig["omega_rot"])

    vals = {**eff.defaults(), "omega_s": 3.0}
    cols = eff.columns(Lg.sig, vals)
    bases = regressor_bases(eff, [Lg()], vals)
    # one step per column, and the searched omega_s as one more step on either column
    assert sorted(len(b.params) for b in bases) == [2, 3, 3] and free_params(eff) == 3
    for b in bases:
        steps = b.columns(Lg.sig, {})
        assert all(np.ptp(c) > 0 for c in steps.values())          # no column is the constant
        for k, c in cols.items():   # where the effect's column is zero, each of its steps is too
            zero = np.asarray(c) == 0
            assert zero.any()
            for name, st in steps.items():
                if name.startswith(f"g_{k}_"):
                    assert not np.any(st[zero]), name
    assert math.isfinite(vals["omega_s"])
