"""`low-speed-grid`: constant-speed friction windows at low rotor speed (0.3-5 rad/s) with the EPS
motor holding the speed in closed loop, under several rack preloads.

`preload-id` drives the rotor through the steering robot and the torsion bar. At low speed that
drive is soft (the torsion bar is c_sen (i_pi / i_APA)^2 ~ 0.3 Nm/rad at the rotor): where the
friction falls with speed (the Stribeck region, eq. 2b) the rotor sticks and slips, and the windows
hold no static friction level. Here the steering wheel is free and the EPS motor itself is the speed
source: the override torque is

    T_override = F_preload / i_APA + u,   u = PI(omega_set - omega_rot)

(the first term cancels the preload as in `preload-id`, the PI controller closes the loop on the
rotor speed the ECU reports). The plant seen by the controller is the 1-mass model, eq. (1d):
J_1m domega_rot/dt = T_1m - F_r / i_APA - T_f, i.e. 1 / (J_1m s) from torque to speed. With

    Kp = J_1m * 2 pi f_c,   Ki = Kp * 2 pi f_c / zero_ratio

the open loop (Kp + Ki/s) / (J_1m s) crosses 0 dB near the bandwidth f_c (|L| = sqrt(1 + 1/zero_ratio^2)
there) and the PI zero sits a factor `zero_ratio` below it. The proportional gain acts as a viscous damping Kp (Nm s/rad) on the rotor, and
that is what sets the bandwidth: where the friction falls with speed, the rotor loop is unstable
(stick-slip) unless Kp exceeds the steepest negative slope of the friction curve. For the Stribeck
curve of eq. (2b), rise exp(-(omega/omega_s)^2), that slope is sqrt(2/e) rise / omega_s, 0.026
Nm s/rad for a 0.06 Nm rise at omega_s = 2 rad/s; Kp = J_1m 2 pi f_c reaches it at f_c = 31 Hz. The
loop delay (ECU speed filter 2 ms, one engine tick, motor delay 0.5 ms and lag 1.5 ms, ~4-5 ms in
all: 360 f_c T_d deg of phase) bounds f_c from above. On the simulated rig with that Stribeck rise,
15 Hz and 30 Hz limit-cycle at 1.5 rad/s without preload, 50 Hz is unstable, and the default 40 Hz
(Kp = 0.033 Nm s/rad, 1.3 x the slope) with the PI zero a factor 5 below holds every speed (the
zero costs 11 deg of phase at f_c). The integrator is clamped so that
|u| <= T_pi_max (anti-windup: it does not integrate further into the clamp), and it carries over
from step to step, so a measure window starts with the friction already compensated.

A speed loop that oscillates instead of holding its set point (more loop delay than the bandwidth
allows, e.g. a late speed signal: measured with a 4 ms late omega_rot at 3000 N, 25 rad/s RMS of
omega_rot over the run at 40 Hz against 1 rad/s at 20 Hz) ends the run with a `procedure` fault that names `bandwidth`: in the
settle and measure steps the speed error's RMS over TAU_SUPERVISE may not exceed OSCILLATION_RMS.
Stick-slip in the Stribeck region stays below it (its speed swings are of the set point's size).

The step structure follows `preload-id` (same event parameters), so `fit friction` takes the
`measure` windows: per preload a `ramp`, then per speed and repetition a `+` and a `-` pass
(accelerate, settle until the speed is within `settle_tol`, measure, brake), then a `return` to the
rack centre (a position loop through the same speed controller).
"""

from __future__ import annotations

import math

from pydantic import Field, model_validator

from epsrig.config import Q
from estimator.params import Mechanics
from rig.config import Limits

from .base import Procedure, ProcedureFault, ProcedureParams, Step, Tick, finite, smooth_ramp
from .preload_id import preload_checks, settle_until
from .safety import LM_FORCE, ROBOT_FREE

#: below this speed `fit friction` treats a window as standstill (identification Settings.omega_min)
OMEGA_MIN = 0.3  # rad/s
#: the speed loop's supervision (module docstring): RMS of the speed error over TAU_SUPERVISE above
#: which the loop oscillates. Measured on the simulated mismatch world: at most 6.8 rad/s in 24 runs
#: of the default grid (the 5 rad/s passes, where the loop is marginal), 31 rad/s with a 4 ms late
#: omega_rot; the threshold sits near their geometric mean
OSCILLATION_RMS = 15.0  # rad/s
TAU_SUPERVISE = 0.2  # s


class LowSpeedGridParams(ProcedureParams):
    preloads: list[float] = Field([0.0, 1500.0, 3000.0], min_length=1,
                                  json_schema_extra={"unit": "N"})  # N, F_r (load-cell sign)
    omega_rot: list[float] = Field([0.4, 0.6, 0.8, 1.0, 1.5, 2.0, 3.0, 5.0], min_length=1,
                                   json_schema_extra={"unit": "rad/s"})  # rad/s magnitudes, + and -
    reps: int = Field(1, ge=1, le=100)  # repetitions of each (preload, speed) pair
    bandwidth: Q("Hz", gt=0, le=60) = 40.0  # speed-loop crossover frequency f_c
    zero_ratio: Q("1", ge=1, le=50) = 5.0  # PI zero at f_c / zero_ratio
    T_pi_max: Q("Nm", gt=0) = 1.0  # clamp of the PI share of the override torque (anti-windup)
    t_preload_ramp: Q("s", gt=0, le=60) = 1.0  # LM force and compensation ramp to a new preload
    t_accel: Q("s", gt=0, le=10) = 0.3  # set-point ramp up to omega_rot
    t_settle: Q("s", ge=0, le=10) = 0.3  # min. constant-speed time before the window
    t_settle_max: Q("s", gt=0, le=60) = 1.5  # max. settle time
    settle_tol: Q("1", gt=0, le=1) = 0.1  # settled: |omega_rot - target| < tol |target| (>= 0.1 rad/s)
    t_settled: Q("s", gt=0, le=10) = 0.1  # ... for this long
    t_measure: Q("s", gt=0, le=60) = 0.8  # measuring window (a `measure` step)
    t_brake: Q("s", gt=0, le=10) = 0.3  # set-point ramp down to 0
    t_return: Q("s", gt=0, le=30) = 1.5  # re-centring of the rack after each preload
    return_tau: Q("s", gt=0, le=10) = 0.3  # time constant of the re-centring position loop
    return_speed_max: Q("rad/s", gt=0) = 10.0  # rotor speed limit while re-centring

    @model_validator(mode="after")
    def _check(self):
        if any(w < OMEGA_MIN for w in self.omega_rot):
            raise ValueError(f"omega_rot: speeds are magnitudes >= {OMEGA_MIN} rad/s (both directions "
                             "are run; slower windows count as standstill in `fit friction`)")
        return self


def pi_gains(J_1m: float, bandwidth: float, zero_ratio: float) -> tuple[float, float]:
    """(Kp, Ki) of the speed PI for the 1-mass plant 1 / (J_1m s) of eq. (1d): crossover at
    `bandwidth` (Hz), PI zero `zero_ratio` below it."""
    w_c = 2.0 * math.pi * bandwidth
    Kp = J_1m * w_c
    return Kp, Kp * w_c / zero_ratio


class SpeedPI:
    """PI speed controller on omega_rot with a clamped output and conditional integration."""

    def __init__(self, Kp: float, Ki: float, u_max: float):
        self.Kp, self.Ki, self.u_max = Kp, Ki, u_max
        self.I = 0.0

    def update(self, w_set: float, w_meas: float, dt: float) -> float:
        """Output u (Nm) for this tick; a missing speed reading holds the integrator."""
        if not math.isfinite(w_meas):
            return max(-self.u_max, min(self.u_max, self.I))
        e = w_set - w_meas
        u = self.Kp * e + self.I
        if abs(u) < self.u_max or u * e < 0:  # anti-windup: no integration further into the clamp
            self.I = max(-self.u_max, min(self.u_max, self.I + self.Ki * e * dt))
            u = self.Kp * e + self.I
        return max(-self.u_max, min(self.u_max, u))


def _speed_law(p: LowSpeedGridParams, F: float, w_set_of):
    """A control law: LM holds F_preload, EPS override = compensation + PI on omega_rot towards
    `w_set_of(tick)`, wheel free. The PI lives in `shared["pi"]` (continuous across steps)."""
    def law(k: Tick) -> None:
        pi = k.shared.get("pi")
        if pi is None:
            pi = k.shared["pi"] = SpeedPI(*pi_gains(k.mech.J_1m, p.bandwidth, p.zero_ratio), p.T_pi_max)
        c = k.cmd
        c.lm_mode, c.F_lm = LM_FORCE, -F
        c.robot_mode, c.omega_sw = ROBOT_FREE, 0.0
        u = pi.update(w_set_of(k), float(k.rd.omega_rot), k.dt)
        c.override_enable, c.T_override = True, F / k.mech.i_APA + u
    return law


def _supervised(p: LowSpeedGridParams, F: float, w: float, law):
    """`law` with the speed loop's supervision: a ProcedureFault when the RMS speed error over
    TAU_SUPERVISE exceeds OSCILLATION_RMS (the loop oscillates)."""
    def run(k: Tick) -> None:
        law(k)
        e = float(k.rd.omega_rot) - w
        if not math.isfinite(e):
            return
        a = math.exp(-k.dt / TAU_SUPERVISE)
        ms = k.state["e2"] = a * k.state.get("e2", e * e) + (1.0 - a) * e * e
        if k.t_step > TAU_SUPERVISE and ms > OSCILLATION_RMS ** 2:
            raise ProcedureFault(
                f"low-speed-grid: the speed loop oscillates at {w:+.2f} rad/s under {F:.0f} N (speed error "
                f"{math.sqrt(ms):.1f} rad/s RMS over {TAU_SUPERVISE:g} s): its bandwidth {p.bandwidth:g} Hz is "
                "too high for this rig's loop delay (a late omega_rot?); run again with a lower one, e.g. "
                f"--set bandwidth={p.bandwidth / 2:g}")
    return run


class LowSpeedGrid(Procedure):
    name = "low-speed-grid"
    title = "low-speed friction grid: EPS motor in closed-loop speed control, wheel free, under preload"
    paper = "Measurement and Identification of Friction Model (Fig. 4 map at low speed; eq. 2b)"
    Params = LowSpeedGridParams

    def plan(self, p: LowSpeedGridParams, mech: Mechanics) -> list[Step]:
        steps: list[Step] = []
        F_prev = 0.0
        for F in p.preloads:
            def ramp(k: Tick, F0=F_prev, F1=F, T=p.t_preload_ramp):
                _speed_law(p, smooth_ramp(k.t_step, T, F0, F1), lambda _k: 0.0)(k)
            steps.append(Step(f"preload {F:.0f} N", "ramp", p.t_preload_ramp, ramp,
                              {"F_preload": F, "F_from": F_prev}))
            for w in p.omega_rot:
                for rep in range(1, p.reps + 1):
                    for sign in (1.0, -1.0):
                        steps += self._pass(p, F, sign * w, rep)
            steps.append(self._return(p, F))
            F_prev = F

        def down(k: Tick, F0=F_prev, T=p.t_preload_ramp):
            _speed_law(p, smooth_ramp(k.t_step, T, F0, 0.0), lambda _k: 0.0)(k)
        steps.append(Step("unload", "ramp", p.t_preload_ramp, down, {"F_preload": 0.0, "F_from": F_prev}))
        return steps

    @staticmethod
    def _pass(p: LowSpeedGridParams, F: float, w: float, rep: int) -> list[Step]:
        tag = f"{F:.0f} N {w:+.2f} rad/s #{rep}"
        ev = {"omega_rot_target": w, "F_preload": F, "rep": rep, "control": "eps_speed_pi"}
        settled = settle_until(w, max(p.settle_tol * abs(w), 0.1), p.t_settle, p.t_settled)
        const = _supervised(p, F, w, _speed_law(p, F, lambda _k: w))
        return [
            Step(f"accel {tag}", "ramp", p.t_accel,
                 _speed_law(p, F, lambda k: smooth_ramp(k.t_step, p.t_accel, 0.0, w)), dict(ev)),
            Step(f"settle {tag}", "settle", max(p.t_settle_max, p.t_settle), const, dict(ev), until=settled,
                 expected=p.t_settle + 0.1),
            Step(f"measure {tag}", "measure", p.t_measure, const, dict(ev)),
            Step(f"brake {tag}", "ramp", p.t_brake,
                 _speed_law(p, F, lambda k: smooth_ramp(k.t_step, p.t_brake, w, 0.0)), dict(ev)),
        ]

    @staticmethod
    def _return(p: LowSpeedGridParams, F: float) -> Step:
        def w_set(k: Tick) -> float:
            w = -finite(k.rd.x_r) * k.mech.i_APA / p.return_tau
            return max(-p.return_speed_max, min(p.return_speed_max, w))
        return Step(f"return {F:.0f} N", "return", p.t_return, _speed_law(p, F, w_set), {"F_preload": F})

    def check(self, p: LowSpeedGridParams, lim: Limits, mech: Mechanics) -> list[str]:
        out = preload_checks(p.preloads, lim, mech, p.T_pi_max)
        wm = max(p.omega_rot)
        travel = wm * (p.t_accel / 2 + p.t_settle_max + p.t_measure + p.t_brake / 2) / mech.i_APA
        if travel > 0.8 * lim.x_r_soft:
            out.append(f"omega_rot: a {wm:.1f} rad/s pass moves the rack up to {travel * 1e3:.1f} mm, more "
                       f"than 80 % of the soft limit {lim.x_r_soft * 1e3:.1f} mm")
        return out
