"""The experiments that separate what the standard pair cannot: `low-speed-grid` (closed-loop speed
control at low speed), `centre-reversal` (lash from the gap rack / tie rod) and `preload-id` with
negative preloads and a seeded random schedule. Plain-data tests of laws, schedules and checks
(the short runs on the simulated rig: tests/sim/test_experiments_on_sim.py)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from epsrig.errors import EpsrigError
from estimator.params import Mechanics
from procedures import get, load_params
from procedures.base import Tick
from procedures.centre_reversal import fit_lash
from procedures.low_speed_grid import SpeedPI, pi_gains
from procedures.preload_id import schedule
from procedures.safety import LM_FORCE, ROBOT_FREE, Demand
from procedures.session import load_rig
from rig.sim.config import load_sim_config

LIMITS = load_rig("sim").limits
MECH = Mechanics()


def rd(**kw):
    base = dict(t=0.0, T_sen=0.0, T_em=0.0, omega_rot=0.0, phi_rot=0.0, F_r=0.0, x_r=0.0, omega_sw=0.0)
    base.update(kw)
    return SimpleNamespace(**base)


def tick(t_step=0.0, shared=None, **kw):
    return Tick(t=t_step, t_step=t_step, rd=rd(**kw), cmd=Demand(), mech=MECH, shared={} if shared is None
                else shared)


# ---- low-speed-grid: controller, plan, checks -----------------------------------------------------
def test_speed_pi_gains_from_inertia():
    Kp, Ki = pi_gains(MECH.J_1m, 40.0, 5.0)
    w_c = 2 * math.pi * 40.0
    assert Kp == pytest.approx(MECH.J_1m * w_c)  # proportional loop Kp / (J_1m w) = 1 at f_c
    assert Ki == pytest.approx(Kp * w_c / 5.0)  # PI zero a factor 5 below f_c
    # the default bandwidth gives the rotor more damping than the steepest Stribeck slope of the sim's
    # default effect, sqrt(2/e) rise / omega_s (eq. 2b): the condition against stick-slip
    st = load_sim_config().effects.stribeck
    p = load_params("low-speed-grid")
    assert pi_gains(MECH.J_1m, p.bandwidth, p.zero_ratio)[0] > 1.2 * math.sqrt(2 / math.e) * st.rise / st.omega_s


def test_speed_pi_anti_windup_and_missing_reading():
    pi = SpeedPI(0.02, 2.0, u_max=0.5)
    for _ in range(20000):  # 20 s with the rotor blocked: the output sits at the clamp
        u = pi.update(1.0, 0.0, 1e-3)
    assert u == 0.5 and pi.I <= 0.5
    # no wound-up integrator: as soon as the speed overshoots, the output leaves the clamp
    assert pi.update(1.0, 1.5, 1e-3) < 0.5
    I = pi.I
    assert pi.update(1.0, math.nan, 1e-3) == pytest.approx(I) and pi.I == I  # NaN holds


def test_low_speed_grid_plan_and_laws():
    p = load_params("low-speed-grid", ["preloads=[0, 2000]", "omega_rot=[0.5, 2]"])
    steps = get("low-speed-grid").plan(p, MECH)
    measures = [s for s in steps if s.phase == "measure"]
    assert {(s.params["F_preload"], s.params["omega_rot_target"]) for s in measures} == {
        (F, w) for F in (0.0, 2000.0) for w in (0.5, -0.5, 2.0, -2.0)}
    for m in measures:  # the `preload-id` event convention: a settle step at the same set-point first
        i = steps.index(m)
        assert steps[i - 1].phase == "settle" and steps[i - 1].params == m.params
    m = next(s for s in measures if s.params["F_preload"] == 2000.0 and s.params["omega_rot_target"] == -2.0)
    k = tick(omega_rot=-2.0)
    m.law(k)
    c = k.cmd
    assert c.lm_mode == LM_FORCE and c.F_lm == -2000.0 and c.robot_mode == ROBOT_FREE
    assert c.override_enable and c.T_override == pytest.approx(2000.0 / MECH.i_APA)  # on target: no PI
    k2 = tick(shared=k.shared, omega_rot=-1.0)  # too slow in the - direction: more - torque
    m.law(k2)
    assert k2.cmd.T_override < 2000.0 / MECH.i_APA
    ret = next(s for s in steps if s.phase == "return")
    k3 = tick(x_r=0.01)
    ret.law(k3)
    assert k3.cmd.T_override < 0  # re-centring: drives the rack towards -x_r


def test_low_speed_grid_checks():
    proc = get("low-speed-grid")
    probs = proc.check(load_params("low-speed-grid", ["preloads=[0, -4500]"]), LIMITS, MECH)
    assert any("linear-motor force limit" in x for x in probs)
    probs = proc.check(load_params("low-speed-grid", ["preloads=[3000]", "T_pi_max=3"]), LIMITS, MECH)
    assert any("override torque limit" in x for x in probs)
    probs = proc.check(load_params("low-speed-grid", ["omega_rot=[40]", "t_settle_max=10"]), LIMITS, MECH)
    assert any("soft limit" in x for x in probs)
    with pytest.raises(EpsrigError, match="omega_rot"):
        load_params("low-speed-grid", ["omega_rot=[0.2]"])


# ---- centre-reversal: fit, plan, checks -----------------------------------------------------------
def test_fit_lash_recovers_jump_and_slope():
    F = 300.0 * np.sin(np.linspace(0, 6 * np.pi, 6000))
    C, lash = 2.2e-7, 3e-4
    rng = np.random.default_rng(1)
    gap = 5e-3 + C * F + 0.5 * lash * np.sign(F) + 1e-6 * rng.standard_normal(F.size)
    r = fit_lash(F, gap, 90.0)
    assert r["lash"] == pytest.approx(lash, abs=5 * r["lash_se"]) and r["lash_se"] < 1e-6
    assert r["compliance"] == pytest.approx(C, rel=0.02)
    r0 = fit_lash(F, 5e-3 + C * F, 90.0)
    assert abs(r0["lash"]) < 1e-12
    assert math.isnan(fit_lash(np.abs(F), gap, 90.0)["lash"])  # one load sign only: no jump to fit


def test_centre_reversal_plan_and_checks():
    p = load_params("centre-reversal", ["n_cycles=2"])
    steps = get("centre-reversal").plan(p, MECH)
    rev = [s for s in steps if s.name.startswith("reverse")]
    assert [s.params["F_level"] for s in rev] == [-p.F_amp, p.F_amp] * 2
    k = tick(x_r=0.002)
    rev[0].law(k)
    assert k.cmd.F_lm == pytest.approx(-p.F_amp)  # starts at +F_amp: F_r = -F_lm
    assert k.cmd.T_override == pytest.approx(-p.k_spring * 0.002 / MECH.i_APA)  # EPS spring
    k = tick(t_step=p.t_reverse, shared=k.shared)
    rev[0].law(k)
    assert k.cmd.F_lm == pytest.approx(p.F_amp) and len(k.shared["gap"]) == 2
    probs = get("centre-reversal").check(load_params("centre-reversal", ["F_amp=4500"]), LIMITS, MECH)
    assert any("linear-motor force limit" in x for x in probs)
    probs = get("centre-reversal").check(load_params("centre-reversal", ["t_reverse=0.01"]), LIMITS, MECH)
    assert any("slew limit" in x for x in probs)


# ---- preload-id: negative preloads and the random schedule ----------------------------------------
def test_preload_id_random_schedule_is_seeded_permutation():
    base = ["preloads=[-3000, -1500, 0, 1500, 3000]", "omega_rot=[2, 5, 10, 20, 40]"]
    given = schedule(load_params("preload-id", base))
    assert given == [(F, [2.0, 5.0, 10.0, 20.0, 40.0]) for F in (-3000.0, -1500.0, 0.0, 1500.0, 3000.0)]
    runs = {s: schedule(load_params("preload-id", [*base, "order=random", f"seed={s}"])) for s in range(4)}
    for sch in runs.values():
        assert sorted(F for F, _ in sch) == [F for F, _ in given]
        assert all(sorted(ws) == given[0][1] for _, ws in sch)
    assert schedule(load_params("preload-id", [*base, "order=random", "seed=2"])) == runs[2]  # seeded
    assert len({tuple(F for F, _ in sch) for sch in runs.values()}) > 1  # the seed matters
    assert schedule(load_params("preload-id", [*base, "order=random", "seed=3", "order_seed=2"])) == runs[2]
    # the plan visits the same (preload, speed) pairs in either order
    pg = get("preload-id").plan(load_params("preload-id", base), MECH)
    pr = get("preload-id").plan(load_params("preload-id", [*base, "order=random", "seed=1"]), MECH)
    key = [(s.params["F_preload"], s.params["omega_rot_target"]) for s in pg if s.phase == "measure"]
    keyr = [(s.params["F_preload"], s.params["omega_rot_target"]) for s in pr if s.phase == "measure"]
    assert sorted(key) == sorted(keyr) and key != keyr
    with pytest.raises(EpsrigError, match="order"):
        load_params("preload-id", ["order=shuffled"])


def test_preload_id_negative_preload_checks():
    proc = get("preload-id")
    assert proc.check(load_params("preload-id", ["preloads=[-3000, 0, 3000]"]), LIMITS, MECH) == []
    probs = proc.check(load_params("preload-id", ["preloads=[-4500, 0]"]), LIMITS, MECH)
    assert any("linear-motor force limit" in x for x in probs)
