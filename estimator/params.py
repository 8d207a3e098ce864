"""The EPS model parameters the estimator needs: the schema of `config/eps.toml` and of the params
files that `epsrig fit` writes (one schema, so a fitted file is a valid `--params`)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from epsrig.config import Q, Section, load_toml, resolve


class Mechanics(Section):
    """The mechanics of eq. (1): gear ratios, the 1-mass effective inertia and the rack travel.

    The one mechanics type of the project: `[mechanics]` of a params file, what the procedures'
    control laws (`Tick.mech`) and the identification (eq. 1d) take.
    """

    i_APA: Q("rad/m", gt=0) = 2400.0      # rack to rotor ratio, phi_rot = i_APA x_r
    i_pi: Q("rad/m", gt=0) = 125.0        # pinion ratio, delta_sw = i_pi x_r
    J_1m: Q("kg m^2", gt=0) = 1.32e-4     # 1-mass effective inertia, motor side (eq. 1b)
    x_r_max: Q("m", gt=0, le=0.5) = 0.075  # rack travel to each side (end stops at +-x_r_max)
    T_em_gain: Q("1", gt=0.5, lt=1.5) = 1.0  # motor torque applied per reported T_em, 1 + g (torque-
                                            # constant error g); eq. (1a) uses T_em_gain * T_em. `fit
                                            # friction` identifies g when the preloads have both signs

    @property
    def m_rack(self) -> float:
        """Rack-side equivalent mass of the 1-mass model, J_1m * i_APA^2 (kg)."""
        return self.J_1m * self.i_APA ** 2

    def omega_sw_of(self, omega_rot: float) -> float:
        """Steering-wheel speed that moves the rotor at omega_rot: omega_sw = omega_rot*i_pi/i_APA."""
        return omega_rot * self.i_pi / self.i_APA


class StaticFriction(Section):
    """Linear approximation of the 2Q static friction map, paper eq. (3) and Table 2."""

    k0_pos: Q("Nm", ge=0) = 0.056
    k0_neg: Q("Nm", ge=0) = 0.1258
    kw_pos: Q("Nms/rad", ge=0) = 4.195e-4
    kw_neg: Q("Nms/rad", ge=0) = 6.658e-5
    kr_pos: Q("Nm/N", ge=0) = 4.993e-5
    kr_neg: Q("Nm/N", ge=0) = 4.345e-5


class LuGre(Section):
    """Dynamic LuGre parameters, paper eq. (2) and Table 2."""

    sigma0: Q("Nm/rad", gt=0) = 4.5
    sigma1_0: Q("Nms/rad", ge=0) = 0.075
    omega_sigma1: Q("rad/s", gt=0) = 0.75
    sigma2: Q("Nms/rad", ge=0) = 0.0


class QuadrantLinear(Section):
    """Eq. (3) fitted on one quadrant (sign omega_rot, sign F_r) of a 4Q map:
    T_fs = k0 + kw |omega_rot| + kr |F_r| (the estimator continues the map with it outside the grid)."""

    k0: Q("Nm", ge=0)
    kw: Q("Nms/rad", ge=0)
    kr: Q("Nm/N", ge=0)


class FrictionMap(Section):
    """Measured static friction map (paper Fig. 4): T_fs at |omega_rot| x F_r grid points.

    `T_pos[i][j]` is the friction level for omega_rot >= 0 at speed `omega[i]`, load `F[j]`;
    `T_neg` likewise for omega_rot < 0 (both positive magnitudes). `spread` and `count` have the
    same shape per direction when known (standard deviation and sample count of each cell).

    2Q map (paper): every `F` >= 0, looked up at |F_r|. 4Q map: `F` has negative entries (preloads of
    both signs were measured), looked up at the signed F_r, so that the level may depend on the
    direction of the load; `quadrants` then holds eq. (3) per quadrant, q1: omega >= 0, F >= 0;
    q2: omega < 0, F >= 0; q3: omega < 0, F < 0; q4: omega >= 0, F < 0 (without it: `[friction]`).
    """

    omega: list[float] = Field(min_length=1)
    F: list[float] = Field(min_length=1)
    quadrants: dict[Literal["q1", "q2", "q3", "q4"], QuadrantLinear] | None = None
    T_pos: list[list[float]]
    T_neg: list[list[float]]
    spread_pos: list[list[float]] | None = None
    spread_neg: list[list[float]] | None = None
    count_pos: list[list[int]] | None = None
    count_neg: list[list[int]] | None = None

    @model_validator(mode="after")
    def _shapes(self):
        n, m = len(self.omega), len(self.F)
        for name in ("T_pos", "T_neg", "spread_pos", "spread_neg", "count_pos", "count_neg"):
            tab = getattr(self, name)
            if tab is not None and (len(tab) != n or any(len(r) != m for r in tab)):
                raise ValueError(f"{name} must be {n} rows (omega) x {m} columns (F)")
        if self.quadrants is not None and set(self.quadrants) != {"q1", "q2", "q3", "q4"}:
            raise ValueError("quadrants must give q1, q2, q3 and q4")
        return self

    @property
    def signed(self) -> bool:
        """A 4Q map: the load axis is the signed F_r."""
        return min(self.F) < 0.0


class EffectEntry(Section):
    """A model effect added to the baseline: its library name and fitted parameters."""

    name: str
    params: dict[str, float] = {}
    file: str | None = None  # user-defined effect file, when not built in


# ---------------------------------------------------------------------------------------------------
# [estimator] section: settings of the rack-force estimator of paper Fig. 8.
class Adaptation(Section):
    """Error-injection friction adaptation (paper "Error Injection", Fig. 13), `[estimator.adaptation]`.

    The k0 integrators run only when every condition holds: |omega_rot| in [omega_min, omega_max]
    (small but non-zero speed), |T_sen| <= T_sen_max (low column torque), |x_r| = |phi_rot/i_APA| <=
    x_r_max (centre position, rack force assumed zero) and sign(omega_rot) == sign(z) (gross sliding, no
    hysteresis branch). dk0/dt = sign(omega_rot) * (T_in - T_f_hat) / tau, T_in = T_1m - J_1m*domega.
    """

    enable: bool = False
    tau: Q("s", gt=0) = 0.5                  # adaptation time constant (1/g_k of Fig. 13)
    omega_min: Q("rad/s", ge=0) = 1.0        # lower speed bound: the rotor must be sliding
    omega_max: Q("rad/s", gt=0) = 40.0       # upper speed bound: "small speed"
    T_sen_max: Q("Nm", gt=0) = 1.0           # low column torque (paper: T_sen < 1 Nm)
    x_r_max: Q("m", gt=0) = 0.005            # centre position window
    k0_min: Q("Nm", ge=0) = 0.0              # clamp of the adapted offsets
    k0_max: Q("Nm", gt=0) = 1.0


class EstimatorSettings(Section):
    """`[estimator]`: the rack-force estimator of paper Fig. 8 - friction compensation (FC, eq. 2-4),
    linear disturbance observer (LDO, eq. 6-11), output filter and time synchronisation. SI units;
    strings with units are accepted ("0.2 rad/s", "2 ms").

    The noise terms set the steady-state Kalman gain of the LDO (the paper's LQE). Defaults come from
    the reference rig's sensors (config/rig.sim.toml [sim.sensors]), see docs/explanation/estimator.md:
      sigma_phi   = sqrt(noise^2 + LSB^2/12) of the resolver angle, LSB = 2 pi/(3 * 2^12) -> 2.5e-4 rad
      sigma_omega = ECU speed-estimate noise 0.1 rad/s (LSB 0.01 rad/s negligible)
      sigma_T     = T_em noise 3 mNm (+ i_pi/i_APA * T_sen noise 0.5 mNm) plus unmodelled torque: the
                    friction-model error (~8 mNm) and the 1-mass residual of the compliant plant
                    (~7.5 mNm = 18 N / i_APA), together ~12 mNm
      q_dF        <= F_amp^2 * omega_max^3 ~ 9e9 N^2/s^3 for the 750 N, 4 Hz validation excitation;
                    1e9 chosen on simulated sweeps (order 2)
    Defaults are the paper's where it gives one. A setting that compensates a property of one rig
    is identified from that rig's logs by `epsrig fit` and written to the params file it writes,
    never left at a value tuned to one rig: `output_lead` (the lag of the ECU signals behind the load
    cell, 0 = none as in the paper) is identified by `fit lugre` from the sweep: the least-squares
    lead of F_r_hat (run without lead) on the load cell's F_r, with a block-bootstrap 95 % interval
    (identification/output_lead.py; [fit.output_lead] records it). `sigma_phi` and `sigma_omega`
    (the measurement noise of R) are measured by `fit lugre` at the rest before the sweep
    (identification/sensor_noise.py; [fit.sensor_noise]); their defaults below are those of the
    reference rig's sensors and only a starting point. `sigma_T` also carries the unmodelled
    torque of the model, so it is a tuning of the model, not a property a rest reveals.
    Standstill: the limiter of eq. (4) (and the bristle freeze) acts only after the SP_A/SP_B window
    has held for standstill_dwell (0.6 s) following motion, so that slow reversals and the start of a
    run, where the load still changes in stick, are not cut (docs/explanation/estimator.md).
    Standstill set-points are ~4 sigma of the observer speed / acceleration noise at standstill
    (0.054 rad/s and 3.3 rad/s^2 at accel_cutoff = 10 Hz).
    """

    fs: Q("Hz", gt=0) = 1000.0               # sample rate the observer is discretised for
    friction_source: str = "auto"            # T_fs from "linear" (eq. 3), "map" (2Q friction_map), "auto"
    friction_speed: str = "observer"         # speed into FC: "measured" omega_rot (paper), LDO "observer"
                                             # omega estimate, or "angle" (rate of the LDO angle)
    dead_zone: Q("rad/s", ge=0) = 0.3        # |speed| below this feeds 0 speed to eq. (2a)
    creep_play: Q("rad", ge=0) = 3e-4        # inside the dead zone eq. (2a) sees the rate of a play
                                             # of this half width on the angle (real creep); 0 = off
    SP_A: Q("rad/s", ge=0) = 0.5             # eq. (4): standstill speed set-point
    SP_B: Q("rad/s^2", ge=0) = 20.0          # eq. (4): standstill acceleration set-point
    standstill_dwell: Q("s", ge=0, le=10.0) = 0.6  # extension of eq. (4): the limiter acts only once
                                             # the rotor has moved and the SP_A/SP_B window has then held
                                             # this long (0 + standstill_freeze = false: eq. (4) as printed)
    standstill_freeze: bool = True           # while that standstill holds, also freeze the bristle
                                             # state z (no creep play): F_r_hat does not drift
    accel_cutoff: Q("Hz", gt=0) = 10.0       # low-pass of the numerical speed derivative (eq. 4)
    output_cutoff: Q("Hz", ge=0) = 0.0       # first-order low-pass on F_r_hat; 0 = off
    sigma_phi: Q("rad", gt=0) = 2.5e-4       # std of the phi_rot measurement noise (R)
    sigma_omega: Q("rad/s", gt=0) = 0.1      # std of the omega_rot measurement noise (R)
    sigma_T: Q("Nm", ge=0) = 0.012           # std of the input torque noise per sample (Q via B_d)
    disturbance_order: int = Field(2, ge=1, le=2)  # eq. (8): 1 = constant (A_d = 0), 2 = with rate
    q_F: Q("N^2/s", gt=0) = 1e3              # spectral density of the rack-force random walk
    q_dF: Q("N^2/s^3", ge=0) = 1e9           # order 2: spectral density of the rack-force rate walk
    output_lead: Q("s", ge=0, le=0.05) = 0.0  # sync of F_r_hat with the load cell: the lag of the
                                             # ECU signals behind it; 0 = paper; `fit lugre` identifies it
                                             # from the sweep (order 2 only)
    delay_torque: Q("s", ge=0, le=0.2) = 0.0  # delay applied to T_sen, T_em (sync to the speed path)
    delay_speed: Q("s", ge=0, le=0.2) = 0.0   # delay applied to omega_rot, phi_rot (sync to torques)
    adaptation: Adaptation = Adaptation()


class EpsParams(Section):
    mechanics: Mechanics = Mechanics()
    friction: StaticFriction = StaticFriction()
    lugre: LuGre = LuGre()
    friction_map: FrictionMap | None = None
    effects: list[EffectEntry] = []
    estimator: EstimatorSettings = EstimatorSettings()
    # free-form provenance written by `epsrig fit` (source logs, ci95, rmse, ...)
    fit: dict = {}


def load_params(path: Path | str, overrides: list[str] | None = None, set_prefix: str = "") -> EpsParams:
    """Load and validate a params file (config/eps.toml or one written by `epsrig fit`); `path` is a
    file or a config name ('eps'), resolved as every config is (`epsrig.config.resolve`)."""
    return load_toml(resolve(path), EpsParams, overrides, set_prefix)

