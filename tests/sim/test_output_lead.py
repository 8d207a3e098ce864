"""The estimator's output lead is the paper's (0) by default and identified from a rig's own sweep by
`fit lugre`: the identified lead tracks the simulator's ECU filter delay (truth from the rig config,
not from the code under test) and lowers the rack-force error where a constant would not fit."""

from __future__ import annotations

import json

import numpy as np
import pytest

from epsrig.cli import main
from epsrig.config import config_path
from estimator.effects import estimate_with_effects, log_effect_signals
from estimator.params import EpsParams, load_params
from identification.output_lead import fit_output_lead, lead_from_logs

SWEEP = {"T_sweep": 8.0, "t_fade": 0.5, "t_pre": 0.5, "t_post": 0.5}
DELAY = "rig.sim.sensors.ecu_filter_delay"


def test_default_output_lead_is_the_papers():
    assert EpsParams().estimator.output_lead == 0.0
    assert load_params(config_path("eps.toml")).estimator.output_lead == 0.0


def test_lead_of_a_delayed_copy():
    """F_hat = F_r delayed by d plus white noise: the lead is d, inside its interval."""
    dt, d = 1e-3, 1.7e-3
    t = np.arange(0.0, 10.0, dt)
    rng = np.random.default_rng(3)

    def F(tt):
        return 700 * np.sin(2 * np.pi * 0.4 * tt * (1 + tt / 5)) + 200 * np.sin(2 * np.pi * 3.1 * tt)

    Fh = F(t - d) + rng.normal(0, 5.0, t.size)
    rate = np.gradient(F(t - d), dt)
    fit = fit_output_lead([(F(t), Fh, rate, dt)])
    assert fit.ci95[0] < d < fit.ci95[1]
    assert fit.lead == pytest.approx(d, abs=0.1e-3)
    # F_hat ahead of F_r: no lag to cancel, written as 0 with a note
    ahead = fit_output_lead([(F(t), F(t + d), np.gradient(F(t + d), dt), dt)])
    assert ahead.lead == 0.0 and ahead.raw < 0 and ahead.notes


@pytest.fixture(scope="module")
def sweeps(sim_log):
    return {d: sim_log("sine-sweep", rig="sim-direct", sets=[f"{DELAY}={d}"], **SWEEP) for d in (0.002, 0.006)}


def _rms(params, log, lead):
    from epsrig.log import LogReader

    s = log_effect_signals(LogReader(log))
    p = params.model_copy(update={"estimator": params.estimator.model_copy(update={"output_lead": lead})})
    e = estimate_with_effects(p, s)["F_r_hat"] - s["F_r"]
    return float(np.sqrt(np.nanmean(e ** 2)))


def test_lead_tracks_the_ecu_delay_of_the_rig(sweeps):
    """Two simulated rigs that differ only in the ECU filter delay (2 vs 6 ms): the identified leads
    differ by those 4 ms (to 10 %: the estimator's own phase is the same on both), and on the slow
    ECU the identified lead cuts the rack-force error by more than a third against lead 0."""
    p = load_params(config_path("eps.toml"))
    a, b = (lead_from_logs([str(sweeps[d])], p) for d in (0.002, 0.006))
    assert b.raw - a.raw == pytest.approx(0.004, rel=0.1)
    assert b.ci95[1] - b.ci95[0] < 1e-3
    assert _rms(p, sweeps[0.006], b.lead) < 0.67 * _rms(p, sweeps[0.006], 0.0)


def test_fit_lugre_writes_the_lead(sweeps, tmp_path, capsys):
    out = tmp_path / "p.toml"
    code = main(["fit", "lugre", str(sweeps[0.006]), "--params", str(config_path("eps.toml")), "--json",
                 "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    doc = json.loads(cap.out)
    p = load_params(out)
    assert p.estimator.output_lead == pytest.approx(doc["output_lead"]["value"]) and p.estimator.output_lead > 0.003
    assert p.fit["output_lead"]["ci95"] == pytest.approx(doc["output_lead"]["ci95"])


def test_fit_lugre_measures_the_sensor_noise(sim_log, tmp_path, capsys):
    """The observer's R from the rig's own rest: a rig with 3x the speed noise and a resolver angle
    noise well above its LSB (truth: the simulator's sensor settings) gets its own sigma_omega and
    sigma_phi (quantisation adds LSB^2/12: 2.2e-8 rad^2 to 1e-6)."""
    log = sim_log("sine-sweep", rig="sim-direct", sets=["rig.sim.sensors.noise_omega_rot=0.3", "rig.sim.sensors.noise_phi_rot=1e-3"],
                  **SWEEP)
    out = tmp_path / "p.toml"
    code = main(["fit", "lugre", str(log), "--params", str(config_path("eps.toml")), "--json", "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    doc = json.loads(cap.out)
    est = load_params(out).estimator
    assert est.sigma_omega == pytest.approx(0.3, rel=0.1)
    assert est.sigma_phi == pytest.approx(1.01e-3, rel=0.1)
    lo, hi = doc["sensor_noise"]["ci95"]["sigma_omega"]
    assert lo < 0.3 < hi and hi - lo < 0.1
