"""The loop a user runs, end to end: `fit friction` on a preload-id log, `fit lugre` on one sine
sweep, then `estimate` with the fitted params on a *different* sweep (another seed: other noise and
plant variation), on the matched simulated plant and with every structural mismatch variant on
(`[sim.mismatch] preset = "all"`, docs/explanation/mismatch-world.md).

Unlike tests/sim/test_estimator_accuracy.py, which runs the estimator with `config/eps.toml` (the
simulator's own friction numbers), the parameters here come from the identification, and the
error is measured on a log the fit did not see. The bounds are the acceptance figures of the
estimator: rack-force RMS error <= 2 % of the 750 N sweep amplitude on the matched plant and
<= 3 % with mismatch on.
"""

from __future__ import annotations

import contextlib
import io
import json

import pytest
from conftest import SHORT

from epsrig.cli import main
from estimator.params import load_params

F_AMP = 750.0  # N, the sine sweep's amplitude (procedure default, paper Fig. 9)
MISMATCH = ("rig.sim.mismatch.preset=\"all\"",)
#: the procedure default's load signs at the short grid's size: the sweep loads the rack both ways
BOTH_SIGNS = [-3000.0, -1500.0, 0.0, 1500.0, 3000.0]


def _cli(*args) -> dict:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main([*map(str, args), "--json"])
    assert code == 0, buf.getvalue()
    return json.loads(buf.getvalue())


def _fit_then_estimate(sim_log, out, sets=()) -> tuple[dict, dict]:
    """Params from fit friction + fit lugre (defaults), the estimate on a held-out sweep; returns
    (estimate with the fitted params, estimate with config/eps.toml on the same sweep)."""
    pre = sim_log("preload-id", rig="sim-direct", sets=list(sets),
                  **{**SHORT["preload-id"], "preloads": BOTH_SIGNS})
    sweep_fit = sim_log("sine-sweep", rig="sim-direct", sets=list(sets), seed=1, **SHORT["sine-sweep"])
    held_out = sim_log("sine-sweep", rig="sim-direct", sets=list(sets), seed=2, **SHORT["sine-sweep"])
    _cli("fit", "friction", pre, "--out", out / "friction.toml")
    _cli("fit", "lugre", sweep_fit, "--params", out / "friction.toml", "--out", out / "fitted.toml")
    assert load_params(out / "fitted.toml").fit, "the fitted params file records its provenance"
    est = _cli("estimate", held_out, "--params", out / "fitted.toml")
    ref = _cli("estimate", held_out, "--params", "eps")
    print(f"\n{sets or 'matched plant'}, held-out sweep: fitted {est['rmse']:.1f} N "
          f"({100 * est['rmse'] / F_AMP:.2f} % of {F_AMP:.0f} N), config/eps.toml {ref['rmse']:.1f} N")
    return est, ref


@pytest.fixture(scope="module")
def matched(sim_log, tmp_path_factory):
    return _fit_then_estimate(sim_log, tmp_path_factory.mktemp("fit_matched"))


@pytest.fixture(scope="module")
def mismatch(sim_log, tmp_path_factory):
    return _fit_then_estimate(sim_log, tmp_path_factory.mktemp("fit_mismatch"), sets=MISMATCH)


def test_fitted_params_estimate_held_out_sweep_matched_plant(matched):
    """Matched plant: <= 2 % of the amplitude (15 N) with the fitted params on the held-out sweep
    (measured 13.1 N, 1.75 %; with the simulator's own numbers from config/eps.toml 14.8 N), and
    not more than 10 % worse than with those true numbers (the fit recovers them)."""
    est, ref = matched
    assert est["rmse"] <= 0.02 * F_AMP
    assert est["rmse"] <= 1.1 * ref["rmse"]


def test_fitted_params_beat_the_defaults_with_mismatch_on(mismatch):
    """Mismatch on, the friction truth is not Table 2: the fitted params estimate the held-out
    sweep better than config/eps.toml (measured 16.9 N against 100.0 N)."""
    est, ref = mismatch
    assert est["rmse"] < 0.9 * ref["rmse"]


def test_fitted_params_estimate_held_out_sweep_mismatch_on(mismatch):
    """Every mismatch variant on: <= 3 % of the amplitude (22.5 N) with the fitted params on the
    held-out sweep (measured 16.9 N, 2.26 %). What it takes: the
    4-quadrant fit with the torque gain and the load-direction factor (fit friction, both preload
    signs), the speed's weight chosen against the load cell (fit lugre; the resolver-derived speed
    alone cost 7.2 % with its rest-noise weight), the LuGre fit driven by the angle's rate (18.7 N
    when it was driven by the resolver-derived omega_rot)."""
    est, _ = mismatch
    assert est["rmse"] <= 0.03 * F_AMP
