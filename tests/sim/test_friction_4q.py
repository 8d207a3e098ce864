"""The 4-quadrant friction map and the motor torque-gain error of `fit friction` (preloads of both
signs), on the simulated rig with the mismatch variants `torque_constant` and `quadrant_friction`,
and the estimator's signed-load lookup."""

from __future__ import annotations

import json

import numpy as np
import pytest

from epsrig.cli import main
from epsrig.config import config_path
from estimator.core import Estimator
from estimator.friction import static_friction
from estimator.offline import estimate_log_arrays
from estimator.params import EpsParams, load_params

SHORT_BOTH = {"preloads": [-3000.0, 0.0, 3000.0], "omega_rot": [5.0, 20.0], "reps": 1, "t_settle": 0.2,
              "t_measure": 0.4, "t_return": 1.0, "order": "random"}
SWEEP = {"T_sweep": 8.0, "t_fade": 0.5, "t_pre": 0.5, "t_post": 0.5}
#: Nm/N  the sim's friction truth with a kr asymmetry well beyond Table 2's (4.99e-5 / 4.35e-5)
KR_POS, KR_NEG = 6.0e-5, 3.0e-5
GAIN = ["rig.sim.mismatch.torque_constant.enabled=true", "rig.sim.mismatch.torque_constant.error=0.03",
        f"rig.sim.friction.kr_pos={KR_POS}", f"rig.sim.friction.kr_neg={KR_NEG}"]
QUAD = ["rig.sim.mismatch.quadrant_friction.enabled=true"]


def _fit(tmp_path, name, *logs, extra=()) -> tuple:
    """`fit friction --json --out` -> (params path, the written EpsParams); the JSON is on stdout."""
    out = tmp_path / f"{name}.toml"
    assert main(["fit", "friction", *map(str, logs), "--out", str(out), "--json", *extra]) == 0
    return out, load_params(out)


def test_torque_gain_separated_from_kr_with_negative_preloads(sim_log, tmp_path, capsys):
    """A 3 % torque-constant error against kr_pos = 2 kr_neg, g within 1 % absolute. With one load sign
    a gain shows as kr -+ g/i_APA (1.25e-5 Nm/N at 3 %, a fifth to two fifths of kr): a 5 % kr
    tolerance (3e-6 / 1.5e-6) fails if the gain leaked into kr."""
    log = sim_log("preload-id", rig="sim-direct", **SHORT_BOTH, sets=GAIN)
    out, p = _fit(tmp_path, "gain", log)
    doc = json.loads(capsys.readouterr().out)
    tg = doc["torque_gain_error"]
    assert tg["determined"] and tg["written"], tg
    assert abs(tg["value"] - 0.03) < 0.01, tg                      # the acceptance: 1 % absolute
    lo, hi = tg["ci95"]
    assert lo < tg["value"] < hi and hi - lo < 0.01, tg            # an interval that resolves 1 %
    assert abs(tg["friction"]["kr_pos"] - KR_POS) < 0.05 * KR_POS, tg["friction"]
    assert abs(tg["friction"]["kr_neg"] - KR_NEG) < 0.05 * KR_NEG, tg["friction"]
    assert {"rests_on", "method", "per_direction", "consistency"} <= set(tg)
    # written: the estimator applies it, and eq. (3) in the file is the friction without g T_em
    assert p.mechanics.T_em_gain == pytest.approx(1.0 + tg["value"])
    assert abs(p.friction.kr_pos - KR_POS) < 0.05 * KR_POS and abs(p.friction.kr_neg - KR_NEG) < 0.05 * KR_NEG
    assert doc["map"] == "4Q" and min(p.friction_map.F) < 0 and p.friction_map.quadrants is not None
    # --no-torque-gain: reported, not written; the friction then carries the gain's share
    f_ng, p_ng = _fit(tmp_path, "nogain", log, extra=["--no-torque-gain"])
    capsys.readouterr()
    assert p_ng.mechanics.T_em_gain == 1.0
    # the estimator uses the gain: on a held-out sweep of the same plant the unmodelled g T_em is
    # 0.03 x 750 N / sqrt 2 = 16 N RMS, against ~15 N of the estimator's own error: in quadrature
    # 22 N without the gain, so 0.85 leaves room for the noise of one 8 s sweep (measured 15.1/20.9)
    sweep = sim_log("sine-sweep", rig="sim-direct", **SWEEP, seed=1, sets=GAIN)
    rms = {}
    for name, f in (("gain", out), ("no gain", f_ng)):
        assert main(["estimate", str(sweep), "--params", str(f), "--json"]) == 0
        rms[name] = json.loads(capsys.readouterr().out)["rmse"]
    assert rms["gain"] <= 0.85 * rms["no gain"], rms
    assert main(["fit", "friction", str(log)]) == 0
    assert "torque-gain error g = +" in capsys.readouterr().err


def test_no_gain_on_a_plant_without_one(sim_log, tmp_path, capsys):
    """Both load signs on the plant with every other mismatch variant on (2-mass, friction at the
    rotor, resolver speed, ECU low-pass, non-Table-2 friction truth) but no torque-constant error:
    g within 0.2 % of 0 (a bias that large would be 2.4 mNm at 3000 N; measured -0.006 %)."""
    sets = ["rig.sim.mismatch.preset=all", "rig.sim.mismatch.quadrant_friction.enabled=false",
            "rig.sim.mismatch.torque_constant.enabled=false"]
    _, p = _fit(tmp_path, "null", sim_log("preload-id", rig="sim-direct", **SHORT_BOTH, sets=sets))
    tg = json.loads(capsys.readouterr().out)["torque_gain_error"]
    assert tg["value"] is not None and abs(tg["value"]) < 0.002, tg
    assert abs(p.mechanics.T_em_gain - 1.0) < 0.002


def test_one_load_sign_gives_2q_and_no_gain(preload_log, tmp_path, capsys):
    """All preloads >= 0 (the standard grid): a 2Q map over |F_r|, the gain reported not identifiable
    and not written (old behaviour unchanged)."""
    out, p = _fit(tmp_path, "one", preload_log)
    tg = json.loads(capsys.readouterr().out)["torque_gain_error"]
    assert tg["value"] is None and not tg["written"] and "not identifiable" in tg["why"]
    assert min(p.friction_map.F) >= 0 and p.friction_map.quadrants is None
    assert p.mechanics.T_em_gain == 1.0
    assert main(["fit", "friction", str(preload_log)]) == 0
    assert "torque-gain error: not identifiable" in capsys.readouterr().err


def test_4q_map_lowers_sweep_error_on_quadrant_friction(sim_log, tmp_path, capsys):
    """Friction whose load term doubles for F_r < 0 (`quadrant_friction` defaults): the 4Q map from
    preloads of both signs against the 2Q map from the same log (`--map 2q`), on a held-out sweep
    with another seed. The 2Q map averages the two load directions, wrong by ~kr/2 |F_r| in every
    quadrant (~45 N at the sweep's 750 N); the 4Q one must cut the RMS error by >= 30 % (the
    reduction the diagnosis asks of a refit). Measured: 15.1 vs 34.5 N (ratio 0.44)."""
    pre = sim_log("preload-id", rig="sim-direct", **SHORT_BOTH, sets=QUAD)
    sweep = sim_log("sine-sweep", rig="sim-direct", **SWEEP, seed=1, sets=QUAD)
    f4, p4 = _fit(tmp_path, "q4", pre, extra=["--report", str(tmp_path / "rep")])
    assert (tmp_path / "rep" / "report.html").exists()
    tg = json.loads(capsys.readouterr().out)["torque_gain_error"]
    f2, _ = _fit(tmp_path, "q2", pre, extra=["--map", "2q"])
    assert json.loads(capsys.readouterr().out)["map"] == "2Q"
    # a load-direction friction is not a gain: the gain alone leaves the speed directions in
    # disagreement; with the load-direction factor on kr (truth 2, the same in both directions) they
    # agree, g is ~0 with an interval covering it, and nothing is written
    assert tg["gain_only"]["consistency"]["consistent"] is False, tg
    assert abs(tg["load_direction_factor"] - 2.0) < 0.1, tg
    assert tg["determined"] and abs(tg["value"]) < 0.002 and not tg["significant"] and not tg["written"], tg
    q = p4.friction_map.quadrants
    assert q["q4"].kr > 1.5 * q["q1"].kr and q["q3"].kr > 1.5 * q["q2"].kr   # truth: 2x
    rms = {}
    for name, f in (("4q", f4), ("2q", f2)):
        assert main(["estimate", str(sweep), "--params", str(f), "--json"]) == 0
        rms[name] = json.loads(capsys.readouterr().out)["rmse"]
    assert rms["4q"] <= 0.7 * rms["2q"], rms


def _map_params(signed: bool) -> EpsParams:
    """A 4Q (or 2Q) map whose level is eq. (3) with kr doubled for F < 0 (exact on the grid)."""
    p = load_params(config_path("eps.toml"))
    fr = p.friction
    om = [2.0, 10.0, 40.0]
    F = [-3000.0, 0.0, 3000.0] if signed else [0.0, 3000.0]

    def lvl(k0, kw, kr, w, f):
        return k0 + kw * w + kr * abs(f) * (2.0 if f < 0 else 1.0)

    tab = {d: [[lvl(getattr(fr, f"k0_{d}"), getattr(fr, f"kw_{d}"), getattr(fr, f"kr_{d}"), w, f) for f in F]
               for w in om] for d in ("pos", "neg")}
    quads = {"q1": ("pos", 1.0), "q2": ("neg", 1.0), "q3": ("neg", 2.0), "q4": ("pos", 2.0)}
    fm = {"omega": om, "F": F, "T_pos": tab["pos"], "T_neg": tab["neg"]}
    if signed:
        fm["quadrants"] = {q: {"k0": getattr(fr, f"k0_{d}"), "kw": getattr(fr, f"kw_{d}"),
                               "kr": s * getattr(fr, f"kr_{d}")} for q, (d, s) in quads.items()}
    return p.model_copy(update={"friction_map": EpsParams.model_validate({"friction_map": fm}).friction_map})


def test_signed_lookup_inside_and_outside_the_grid():
    """Inside the grid the 4Q map is looked up at the signed F_r; beyond it (|F| 5000 N, 80 rad/s)
    it continues with the quadrant's eq. (3); the 2Q map of the same rig cannot tell the load sign."""
    p4, p2 = _map_params(True), _map_params(False)
    fr = p4.friction
    w = np.array([10.0, 10.0, -10.0, -10.0, 80.0, -80.0])
    F = np.array([1500.0, -1500.0, 1500.0, -1500.0, -5000.0, -5000.0])
    want = np.array([fr.k0_pos + fr.kw_pos * 10 + fr.kr_pos * 1500, fr.k0_pos + fr.kw_pos * 10 + 2 * fr.kr_pos * 1500,
                     fr.k0_neg + fr.kw_neg * 10 + fr.kr_neg * 1500, fr.k0_neg + fr.kw_neg * 10 + 2 * fr.kr_neg * 1500,
                     fr.k0_pos + fr.kw_pos * 80 + 2 * fr.kr_pos * 5000, fr.k0_neg + fr.kw_neg * 80 + 2 * fr.kr_neg * 5000])
    np.testing.assert_allclose(static_friction(w, F, p4), want, rtol=1e-12)
    T2 = static_friction(w[:4], F[:4], p2)
    assert T2[0] == T2[1] and T2[2] == T2[3]


def test_online_and_offline_agree_with_a_4q_map_and_a_gain():
    """The signed map and T_em_gain are in the one compiled step: Estimator.step over the samples gives
    estimate_log_arrays bit for bit."""
    p = _map_params(True)
    p = p.model_copy(update={"mechanics": p.mechanics.model_copy(update={"T_em_gain": 1.03})})
    t = np.arange(2000) * 1e-3
    w = 20.0 * np.sin(2 * np.pi * 1.0 * t)
    sig = {"t": t, "omega_rot": w, "phi_rot": np.cumsum(w) * 1e-3, "T_sen": 0.5 * np.sin(2 * np.pi * t),
           "T_em": 0.8 * np.sin(2 * np.pi * t + 0.3)}
    off = estimate_log_arrays(p, sig)
    est = Estimator(p)
    on = np.array([est.step(sig["T_sen"][k], sig["T_em"][k], w[k], sig["phi_rot"][k])[0] for k in range(len(t))])
    np.testing.assert_array_equal(on, off["F_r_hat"])
    p1 = p.model_copy(update={"mechanics": p.mechanics.model_copy(update={"T_em_gain": 1.0})})
    assert not np.allclose(estimate_log_arrays(p1, sig)["F_r_hat"], off["F_r_hat"])   # the gain acts
