"""Unit tests of the estimator numerics on arrays: friction kernels (eq. 2, 3, 2Q map),
observer design (eq. 6-11), the single online/offline kernel, sync, limiter, re-configuration,
smoother and the adaptation update logic. Accuracy on the simulated rig: test_estimator_accuracy.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.signal import cont2discrete

from epsrig.errors import EpsrigError
from estimator import OUT_NAMES, Estimator, estimate_log_arrays
from estimator.adaptation import torque_injection_update
from estimator.friction import (
    FP_NAMES,
    friction_vector,
    lugre_run,
    static_friction,
    static_friction_linear,
)
from estimator.observer import MODE_FRICTION, design_observer, extended_model, observability_rank
from estimator.params import EpsParams, FrictionMap
from rig.sim.config import SimConfig
from rig.sim.lugre import bristle_update, friction_torque, static_map

DT = 1e-3
SIM_FRICTION = SimConfig().friction


def params(**est) -> EpsParams:
    p = EpsParams()
    for k, v in est.items():
        setattr(p.estimator, k, v)
    return p


# ---------------------------------------------------------------------------------------------------
# friction, eq. (2), (3), 2Q map
def test_static_friction_linear_eq3():
    p = EpsParams().friction
    w = np.array([10.0, -10.0, 0.0])
    F = np.array([-1000.0, 1000.0, 0.0])
    T = static_friction_linear(w, F, p.k0_pos, p.k0_neg, p.kw_pos, p.kw_neg, p.kr_pos, p.kr_neg)
    assert T[0] == pytest.approx(0.056 + 4.195e-4 * 10 + 4.993e-5 * 1000)
    assert T[1] == pytest.approx(0.1258 + 6.658e-5 * 10 + 4.345e-5 * 1000)
    assert T[2] == pytest.approx(0.056)


def test_friction_map_bilinear_reproduces_bilinear_table_and_continues_with_eq3():
    # a table sampled from a function bilinear in (|omega|, |F|) is reproduced exactly inside the grid
    om, F = [0.0, 5.0, 20.0], [0.0, 1500.0, 3000.0]

    def f_pos(w, f):
        return 0.05 + 1e-3 * w + 4e-5 * f + 1e-7 * w * f

    def f_neg(w, f):
        return 0.12 + 2e-4 * w + 3e-5 * f

    p = EpsParams(friction_map=FrictionMap(omega=om, F=F,
                                           T_pos=[[f_pos(w, f) for f in F] for w in om],
                                           T_neg=[[f_neg(w, f) for f in F] for w in om]))
    w = np.array([2.5, 12.0, -7.0, -19.0])
    Fr = np.array([700.0, -2100.0, 300.0, 2999.0])
    got = static_friction(w, Fr, p)
    want = np.where(w >= 0, f_pos(np.abs(w), np.abs(Fr)), f_neg(np.abs(w), np.abs(Fr)))
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # beyond the grid's last cell: eq. (3) of params.friction (the map's offset faded out)
    fr = p.friction
    assert static_friction(50.0, 5000.0, p) == pytest.approx(fr.k0_pos + fr.kw_pos * 50.0 + fr.kr_pos * 5000.0)
    # continuous at the edge
    assert static_friction(20.0 + 1e-9, 3000.0, p) == pytest.approx(f_pos(20.0, 3000.0), rel=1e-9)
    # "linear" source ignores the map
    assert static_friction(2.5, 700.0, p, source="linear") == pytest.approx(
        0.056 + 4.195e-4 * 2.5 + 4.993e-5 * 700)


def test_friction_map_sweep_faster_than_its_grid_follows_eq3():
    """A map measured on |omega| <= 30 rad/s (a preload grid), evaluated on a sweep reaching 100 rad/s:
    beyond one grid cell past the edge T_fs is eq. (3) (not the level held at 30 rad/s), and the map
    blends into it without a step; below the grid it keeps its edge offset with the eq. (3) slope."""
    fr = EpsParams().friction
    om, F = [2.0, 5.0, 10.0, 20.0, 30.0], [0.0, 1500.0, 3000.0]

    def lin(w, f, pos):
        return (fr.k0_pos + fr.kw_pos * w + fr.kr_pos * f) if pos else (fr.k0_neg + fr.kw_neg * w + fr.kr_neg * f)

    # the measured map sits 5 mNm above eq. (3) (a curvature eq. 3 does not have)
    p = EpsParams(friction_map=FrictionMap(omega=om, F=F, T_pos=[[lin(w, f, True) + 0.005 for f in F] for w in om],
                                           T_neg=[[lin(w, f, False) + 0.005 for f in F] for w in om]))
    t = np.arange(0.0, 4.0, DT)
    w = 100.0 * np.sin(2 * np.pi * 0.5 * t)
    Fr = 2000.0 * np.sin(2 * np.pi * 0.5 * t + 0.3)
    T_map = static_friction(w, Fr, p)
    T_lin = static_friction(w, Fr, p, source="linear")
    fast = np.abs(w) >= 40.0
    assert fast.sum() > 1000
    np.testing.assert_allclose(T_map[fast], T_lin[fast], rtol=1e-12)
    inside = (np.abs(w) >= 2.0) & (np.abs(w) <= 30.0) & (np.abs(Fr) <= 3000.0)
    np.testing.assert_allclose(T_map[inside] - T_lin[inside], 0.005, atol=1e-12)
    assert static_friction(0.5, 100.0, p) == pytest.approx(lin(0.5, 100.0, True) + 0.005)
    same_dir = np.sign(w[1:]) == np.sign(w[:-1])      # (T_fs jumps where the direction changes)
    assert np.max(np.abs(np.diff(T_map))[same_dir]) < 1e-3  # no step where the blend starts or ends
    # the LuGre friction torque of the sweep then also follows eq. (3) at high speed (to 2 % of the
    # 5 mNm map offset: the bristle state relaxes at |omega| sigma0 / T_fs > 1000 1/s there)
    Tf_map = lugre_run(w, Fr, p, DT)
    Tf_lin = lugre_run(w, Fr, p, DT, source="linear")
    np.testing.assert_allclose(Tf_map[fast], Tf_lin[fast], atol=1e-4)


def test_lugre_exact_update_constant_speed():
    p = EpsParams()
    w, F, n = 0.5, 800.0, 400
    T_f, z = lugre_run(np.full(n, w), np.full(n, F), p, DT, return_z=True)
    Tfs = 0.056 + 4.195e-4 * w + 4.993e-5 * F
    a = w * 4.5 / Tfs
    z_exact = Tfs / 4.5 * (1.0 - np.exp(-a * DT * np.arange(1, n + 1)))
    np.testing.assert_allclose(z, z_exact, rtol=1e-10, atol=1e-15)
    assert T_f[-1] == pytest.approx(Tfs, rel=1e-3)      # steady state: T_f -> T_fs (sigma2 = 0)


def test_lugre_stable_at_high_speed_and_converges_with_step():
    """Explicit Euler diverges for a*dt > 2 (omega 100 rad/s: a*dt ~ 7); the exact update never
    overshoots, and it agrees with a 20x finer step on a speed sine."""
    p = EpsParams()
    T_f, z = lugre_run(np.full(100, -100.0), np.zeros(100), p, DT, return_z=True)
    assert np.all(np.abs(z) <= 0.1258 / 4.5 * (1 + 1e-12) + 6.658e-5 * 100 / 4.5)
    assert T_f[-1] == pytest.approx(-(0.1258 + 6.658e-5 * 100), rel=1e-9)
    t = np.arange(0, 2.0, DT)
    w = 30 * np.sin(2 * np.pi * 1.0 * (t + DT / 2))     # speed held over each step: its mid value
    coarse = lugre_run(w, 500.0, p, DT)
    tf = np.arange(0, 2.0, DT / 20)
    fine = lugre_run(30 * np.sin(2 * np.pi * tf), 500.0, p, DT / 20)[19::20]
    assert np.sqrt(np.mean((coarse - fine) ** 2)) < 0.01 * np.sqrt(np.mean(fine**2))


def test_lugre_run_overrides_and_packed_vector_agree():
    p = EpsParams()
    w = 5 * np.sin(np.linspace(0, 20, 3000))
    a = lugre_run(w, 300.0, p, DT, sigma0=6.0, sigma1_0=0.05, omega_sigma1=1.0)
    fp = friction_vector(p, sigma0=6.0, sigma1_0=0.05, omega_sigma1=1.0)
    b = lugre_run(w, 300.0, fp, DT)
    np.testing.assert_array_equal(a, b)
    c = lugre_run(w, 300.0, p, DT)
    assert not np.allclose(a, c)
    with pytest.raises(KeyError):
        friction_vector(p, sigma9=1.0)
    assert len(FP_NAMES) == 10


# ---------------------------------------------------------------------------------------------------
# observer, eq. (6)-(11)
@pytest.mark.parametrize("order", [1, 2])
def test_observer_design_exact_discretisation_dare_and_observability(order):
    J, i, fs = 1.32e-4, 2400.0, 1000.0
    A, B, C = extended_model(J, i, order=order)
    n = A.shape[0]
    assert observability_rank(A, C) == n                       # eq. (9): full rank
    assert observability_rank(A, C[1:2]) == n - 1              # omega alone: phi not observable
    d = design_observer(J, i, fs, 2.5e-4, 0.1, 0.006, 1e3, order=order, q_dF=1e9)
    Ad, Bd, *_ = cont2discrete((A, B, C, np.zeros((2, 1))), 1 / fs, method="zoh")
    np.testing.assert_allclose(d.Ad[:n, :n], Ad, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(d.Bd[:n], Bd[:, 0], rtol=1e-12, atol=1e-18)
    # P solves the DARE and K is its steady-state gain
    P, Adn, Q, R = d.P[:n, :n], d.Ad[:n, :n], d.Qd[:n, :n], d.R
    res = Adn @ P @ Adn.T - P - Adn @ P @ C.T @ np.linalg.inv(C @ P @ C.T + R) @ C @ P @ Adn.T + Q
    assert np.max(np.abs(res)) < 1e-9 * np.max(np.abs(P))
    np.testing.assert_allclose(d.K[:n], P @ C.T @ np.linalg.inv(C @ P @ C.T + R))
    assert np.all(np.abs(d.poles) < 1.0)                        # stable error dynamics
    assert d.obs_rank == n


def test_observer_noise_trades_bandwidth():
    slow = design_observer(1.32e-4, 2400, 1000, 2.5e-4, 0.1, 0.006, 1e3, order=1)
    fast = design_observer(1.32e-4, 2400, 1000, 2.5e-4, 0.1, 0.006, 1e7, order=1)
    assert fast.bandwidth_hz > 3 * slow.bandwidth_hz


def test_observer_friction_mode_scales_disturbance():
    d = design_observer(1.32e-4, 2400, 1000, 2.5e-4, 0.1, 0.006, 1e3, mode=MODE_FRICTION, order=1)
    assert d.A[1, 2] == pytest.approx(-1 / 1.32e-4)


# ---------------------------------------------------------------------------------------------------
# synthetic 1-mass data (eq. 1d) with known friction and rack force
def sim_friction(z: float, w: float, F: float, h: float) -> tuple[float, float]:
    """One sub-step of the simulator's LuGre friction (rig/sim/lugre.py, eq. 2 + 3, its Table 2
    numbers): the truth comes from the plant's code, not from the estimator's kernel under test."""
    fr = SIM_FRICTION
    T_fs = static_map(w, F, fr.k0_pos, fr.k0_neg, fr.kw_pos, fr.kw_neg, fr.kr_pos, fr.kr_neg)
    z_new = bristle_update(z, w, T_fs, fr.sigma0, h)
    return z_new, friction_torque(z, z_new, w, h, fr.sigma0, fr.sigma1_0, fr.omega_sigma1, fr.sigma2)


def one_mass(n=6000, F_amp=600.0, f=1.5, friction=True, seed=0, noise=True, delay_T=0):
    """Exact simulation of J domega = T_1m - F_r/i - T_f with a P-D 'spring' in T_em, 20 sub-steps."""
    p = EpsParams()
    J, i = p.mechanics.J_1m, p.mechanics.i_APA
    rng = np.random.default_rng(seed)
    sub = 20
    h = DT / sub
    phi = w = 0.0
    out = {k: np.empty(n) for k in ("T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "T_f")}
    t = np.arange(n) * DT
    F = F_amp * np.sin(2 * np.pi * f * t) * np.minimum(t / 0.5, 1.0)
    T_sen = 0.3 * np.sin(2 * np.pi * 0.7 * t)
    z = 0.0
    for k in range(n):
        T_em = -(60000.0 * phi / i + 6000.0 * w / i) / i
        T1m = T_em + p.mechanics.i_pi / i * T_sen[k]
        Tf_acc = 0.0
        for _ in range(sub):
            if friction:
                z, Tf = sim_friction(z, w, F[k], h)
            else:
                Tf = 0.0
            Tf_acc += Tf / sub
            w += h * (T1m - F[k] / i - Tf) / J
            phi += h * w
        out["T_sen"][k], out["T_em"][k], out["omega_rot"][k], out["phi_rot"][k] = T_sen[k], T_em, w, phi
        out["F_r"][k], out["T_f"][k] = F[k], Tf_acc
    if noise:
        out["T_em"] = out["T_em"] + 0.003 * rng.standard_normal(n)
        out["T_sen"] = out["T_sen"] + 0.01 * rng.standard_normal(n)
        out["omega_rot"] = out["omega_rot"] + 0.1 * rng.standard_normal(n)
        out["phi_rot"] = out["phi_rot"] + 2.5e-4 * rng.standard_normal(n)
    if delay_T:
        for s in ("T_sen", "T_em"):
            out[s] = np.concatenate([out[s][delay_T:], np.repeat(out[s][-1], delay_T)])
    out["t"] = t
    return out


@pytest.fixture(scope="module")
def synth():
    return one_mass()


def rms(x):
    return float(np.sqrt(np.nanmean(np.asarray(x) ** 2)))


def test_online_step_equals_offline_bitwise(synth):
    """One kernel: Estimator.step() sample by sample == estimate_log_arrays() (all outputs, bitwise),
    including NaN holes, T_extra, the adaptation and the friction re-configuration."""
    sig = {k: v.copy() for k, v in synth.items()}
    sig["omega_rot"][100:103] = np.nan
    sig["T_sen"][:5] = np.nan
    T_extra = 0.01 * np.sin(np.arange(sig["t"].size) * 0.01)
    p = params(adaptation=EpsParams().estimator.adaptation.model_copy(update={"enable": True}))
    for mode in ("rack_force", "friction"):
        off = estimate_log_arrays(p, sig, fc=True, T_extra=T_extra, mode=mode)
        est = Estimator(p, fc=True, mode=mode)
        on = np.empty((sig["t"].size, len(OUT_NAMES)))
        for k in range(sig["t"].size):
            est.step(sig["T_sen"][k], sig["T_em"][k], sig["omega_rot"][k], sig["phi_rot"][k],
                     T_extra=T_extra[k], F_r=sig["F_r"][k])
            on[k] = est.last
        for j, name in enumerate(OUT_NAMES):
            np.testing.assert_array_equal(on[:, j], off[name], err_msg=f"{mode}: {name}")
    # outputs are NaN until every input was seen, then finite
    assert np.isnan(off["F_r_hat"][:5]).all() and np.isfinite(off["F_r_hat"][5:]).all()


def test_rack_force_tracks_without_friction():
    """Frictionless 1-mass data: F_r_hat follows F_r (output lead off: no sensor delay here)."""
    s = one_mass(friction=False)
    out = estimate_log_arrays(params(output_lead=0.0), s, fc=False)
    e = out["F_r_hat"][1000:] - s["F_r"][1000:]
    assert rms(e) < 0.03 * 600


def test_friction_compensation_on_one_mass(synth):
    out_fc = estimate_log_arrays(params(output_lead=0.0), synth, fc=True)
    out_no = estimate_log_arrays(params(output_lead=0.0), synth, fc=False)
    e_fc = rms(out_fc["F_r_hat"][1000:] - synth["F_r"][1000:])
    e_no = rms(out_no["F_r_hat"][1000:] - synth["F_r"][1000:])
    assert e_fc < 0.05 * 600 and e_no > 3 * e_fc
    assert rms(out_fc["T_f_hat"][1000:] - synth["T_f"][1000:]) < 0.25 * rms(synth["T_f"])


def test_friction_reconfiguration_fig9(synth):
    """F_r measured -> the observer's disturbance is the friction torque (paper Fig. 9)."""
    # friction flips within ms at each reversal: a faster disturbance model than for F_r
    out = estimate_log_arrays(params(output_lead=0.0, q_dF=1e10), synth, mode="friction")
    e = out["T_f_obs"][1000:] - synth["T_f"][1000:]
    assert rms(e) < 0.1 * rms(synth["T_f"][1000:])
    # and the friction model (fed by the measured F_r in this mode) agrees with the observed friction
    assert rms(out["T_f_model"][1000:] - out["T_f_obs"][1000:]) < 0.1 * rms(synth["T_f"][1000:])
    np.testing.assert_array_equal(out["F_r_hat"], synth["F_r"])      # the input passed through


def test_time_sync_delay_aligns_torque():
    """Torques arriving 3 samples early: delay_torque = 3 ms restores the aligned estimate."""
    aligned = one_mass(n=3000, seed=1)
    early = one_mass(n=3000, seed=1, delay_T=3)
    a = estimate_log_arrays(params(output_lead=0.0), aligned)["F_r_hat"]
    b = estimate_log_arrays(params(output_lead=0.0, delay_torque=0.003), early)["F_r_hat"]
    c = estimate_log_arrays(params(output_lead=0.0), early)["F_r_hat"]
    assert rms(b[500:-10] - a[500:-10]) < 0.02 * rms(a[500:-10] - aligned["F_r"][500:-10]) + 1.0
    assert rms(c[500:-10] - a[500:-10]) > 10 * rms(b[500:-10] - a[500:-10])


def test_T_extra_is_a_motor_side_torque_like_friction(synth):
    """An extra 0.05 Nm measured in T_em and declared as T_extra leaves F_r_hat unchanged (no FC)."""
    s2 = dict(synth)
    s2["T_em"] = synth["T_em"] + 0.05
    a = estimate_log_arrays(params(), synth, fc=False)["F_r_hat"]
    b = estimate_log_arrays(params(), s2, fc=False, T_extra=np.full(synth["t"].size, 0.05))["F_r_hat"]
    np.testing.assert_allclose(a, b, atol=1e-6)
    c = estimate_log_arrays(params(), s2, fc=False)["F_r_hat"]
    assert np.mean(c[100:] - a[100:]) == pytest.approx(0.05 * 2400, rel=0.02)


def test_limiter_and_dead_zone_at_standstill():
    """Standstill (eq. 4): the compensation never exceeds |T_1m|, and the bristle state does not move
    on speed noise inside the dead zone."""
    n = 3000
    rng = np.random.default_rng(3)
    sig = {"T_sen": np.zeros(n), "T_em": np.full(n, 0.02), "omega_rot": 0.02 * rng.standard_normal(n),
           "phi_rot": 1e-5 * rng.standard_normal(n)}
    # a history that leaves z at the negative sliding level, then standstill
    sig["omega_rot"][:200] = -20.0
    sig["phi_rot"][:200] = -20.0 * DT * np.arange(200)
    sig["phi_rot"][200:] += sig["phi_rot"][199]
    out = estimate_log_arrays(params(friction_speed="measured"), sig)
    still = slice(1500, None)       # after the standstill dwell (0.6 s) of the debounced limiter
    assert np.all(out["limiter"][still] == 1.0)
    assert np.all(np.abs(out["T_f_hat"][still]) <= np.abs(out["T_1m"][still]) + 1e-15)
    assert np.ptp(out["z"][still]) < 1e-9
    off = estimate_log_arrays(params(friction_speed="measured", dead_zone=0.0, SP_A=0.0), sig)
    assert np.ptp(off["z"][still]) > 1e-5          # without the dead zone z wanders on the noise
    assert np.max(np.abs(off["T_f_hat"][250:]) - np.abs(off["T_1m"][250:])) > 0.05  # not limited


def _first(mask) -> int:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else -1


def test_standstill_dwell_debounces_the_limiter():
    """Extension of eq. (4): the limiter (and the bristle freeze) acts only after the rotor has moved
    and the SP_A/SP_B window has then held for `standstill_dwell`; a slow reversal that crosses the
    window faster is not limited; dwell 0 is eq. (4) as printed."""
    n = 3000
    sig = {"T_sen": np.zeros(n), "T_em": np.full(n, 0.02), "omega_rot": np.zeros(n), "phi_rot": np.zeros(n)}
    sig["omega_rot"][:200] = -20.0
    sig["phi_rot"][:200] = -20.0 * DT * np.arange(200)
    sig["phi_rot"][200:] = sig["phi_rot"][199]
    raw = estimate_log_arrays(params(friction_speed="measured", standstill_dwell=0.0), sig)["limiter"]
    deb = estimate_log_arrays(params(friction_speed="measured", standstill_dwell=0.25), sig)["limiter"]
    i0 = _first(raw[200:] > 0.5) + 200
    assert 200 < i0 < 400
    assert _first(deb[200:] > 0.5) + 200 == i0 + 250          # exactly the dwell later, then held
    assert np.all(deb[i0 + 250:] == 1.0)
    # slow reversal: omega from +2 to -2 rad/s at 10 rad/s^2 crosses |omega| < 0.5 in 100 ms
    t = np.arange(n) * DT
    w = np.clip(2.0 - 10.0 * (t - 1.0), -2.0, 2.0)
    rev = {"T_sen": np.zeros(n), "T_em": np.full(n, 0.02), "omega_rot": w, "phi_rot": np.cumsum(w) * DT}
    lim0 = estimate_log_arrays(params(friction_speed="measured", standstill_dwell=0.0), rev)["limiter"]
    lim1 = estimate_log_arrays(params(friction_speed="measured"), rev)["limiter"]
    assert 80 <= lim0[500:].sum() <= 120 and lim1.sum() == 0
    # never moved since the start: no latch with a dwell (the load may still change in stick)
    rest = {k: np.zeros(n) for k in ("T_sen", "T_em", "omega_rot", "phi_rot")}
    assert estimate_log_arrays(params(), rest)["limiter"].sum() == 0
    assert estimate_log_arrays(params(standstill_dwell=0.0), rest)["limiter"][50:].min() == 1.0


def test_standstill_freeze_stops_creep_following():
    """While the debounced standstill holds, standstill_freeze keeps z constant although the angle
    creeps beyond the creep play; without the freeze the play passes the creep into z."""
    n = 4000
    sig = {"T_sen": np.zeros(n), "T_em": np.full(n, 0.05), "omega_rot": np.zeros(n), "phi_rot": np.zeros(n)}
    sig["omega_rot"][:200] = -20.0
    sig["phi_rot"][:200] = -20.0 * DT * np.arange(200)
    sig["phi_rot"][200:] = sig["phi_rot"][199] + 0.004 * DT * np.arange(n - 200)   # 4 mrad/s creep
    fr = estimate_log_arrays(params(), sig)
    lo = estimate_log_arrays(params(standstill_freeze=False), sig)
    late = slice(1500, None)
    assert np.all(fr["limiter"][late] == 1.0)
    assert np.ptp(fr["z"][late]) == 0.0
    assert np.ptp(lo["z"][late]) > 1e-3


def test_smoother_beats_causal(synth):
    out = estimate_log_arrays(params(output_lead=0.0), synth, smoother=True)
    e_c = rms(out["F_r_hat"][1000:-200] - synth["F_r"][1000:-200])
    e_s = rms(out["F_r_smooth"][1000:-200] - synth["F_r"][1000:-200])
    assert e_s < e_c


def test_settings_errors():
    with pytest.raises(EpsrigError, match="friction_speed"):
        Estimator(params(friction_speed="psychic"))
    with pytest.raises(EpsrigError, match="sample rate"):
        estimate_log_arrays(params(), {"t": np.arange(10) * 2e-3, **{k: np.zeros(10) for k in
                                       ("T_sen", "T_em", "omega_rot", "phi_rot")}})
    with pytest.raises(EpsrigError, match="phi_rot"):
        estimate_log_arrays(params(), {k: np.zeros(10) for k in ("T_sen", "T_em", "omega_rot")})
    with pytest.raises(EpsrigError, match="map"):
        Estimator(params(friction_source="map"))
    with pytest.raises(EpsrigError, match="sync buffer"):
        Estimator(params(delay_speed=0.2, fs=2000.0))


def test_step_accepts_python_ints_and_returns_floats():
    est = Estimator(EpsParams())
    F, T = est.step(0, 0, 0, 0)
    assert isinstance(F, float) and isinstance(T, float) and math.isfinite(F)
    assert est.k0 == (0.056, 0.1258)


# ---------------------------------------------------------------------------------------------------
# adaptation
def test_torque_injection_update():
    class P:
        kw_pos, kw_neg, kr_pos, kr_neg = 4e-4, 7e-5, 5e-5, 4e-5

    assert torque_injection_update([0.07, 0.08, 0.5], 1) == pytest.approx(0.08)       # median
    assert torque_injection_update([-0.13, -0.12], -1, P) == pytest.approx(0.125)
    k0 = torque_injection_update([0.08], 1, P, omega_rot=[2.0], F_r=[100.0])
    assert k0 == pytest.approx(0.08 - 4e-4 * 2 - 5e-5 * 100)
    with pytest.raises(ValueError):
        torque_injection_update([np.nan], 1)
    with pytest.raises(ValueError):
        torque_injection_update([0.1], 0)


def test_error_injection_moves_k0_towards_truth_on_one_mass():
    """Slow centred motion at F_r = 0: the direction-gated integrators pull wrong offsets to the truth."""
    p0 = EpsParams()
    n = 12000
    J = p0.mechanics.J_1m
    w = phi = z = 0.0
    sig = {k: np.empty(n) for k in ("T_sen", "T_em", "omega_rot", "phi_rot")}
    integ = 0.0
    for k in range(n):
        w_ref = 5.0 * math.copysign(1.0, math.sin(2 * math.pi * 0.5 * k * DT))
        e = w_ref - w
        integ += e * DT
        T_em = 0.02 * e + 0.5 * integ
        for _ in range(10):
            z, Tf = sim_friction(z, w, 0.0, DT / 10)
            w += DT / 10 * (T_em - Tf) / J
            phi += DT / 10 * w
        sig["T_sen"][k], sig["T_em"][k], sig["omega_rot"][k], sig["phi_rot"][k] = 0.0, T_em, w, phi
    from estimator.adaptation import error_injection_run

    bad = EpsParams()
    true = SIM_FRICTION
    bad.friction.k0_pos, bad.friction.k0_neg = 1.5 * true.k0_pos, 0.5 * true.k0_neg
    res = error_injection_run(bad, sig)
    assert res["active_fraction"] > 0.3
    assert res["k0_pos"] == pytest.approx(true.k0_pos, rel=0.1)
    assert res["k0_neg"] == pytest.approx(true.k0_neg, rel=0.1)


def test_exact_expm_used_not_euler():
    d = design_observer(1.32e-4, 2400, 1000, 2.5e-4, 0.1, 0.006, 1e3, order=2, q_dF=1e9)
    A = d.A
    np.testing.assert_allclose(d.Ad, sla.expm(A * 1e-3), rtol=1e-12, atol=1e-15)
