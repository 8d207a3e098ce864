"""The built-in effect library. Each effect is a physical term added to the 1-mass model of
paper eq. (1d) with the LuGre/eq. (3) friction; see `core.py` for the interface (each is an `Effect` subclass) and sign convention
(T_extra acts like friction: J_1m domega = T_1m - F_r/i_APA - T_f - T_extra).

`u` below is the friction direction (normalised LuGre bristle state, = sign(omega_rot) in gross
sliding, eq. 2a), `u+ = max(u, 0)`, `u- = min(u, 0)`; `r = i_pi / i_APA`.

With each effect: its excitation check (the figure `diagnose` reports when the logs barely move its
regressor, thresholds as named constants beside it), the run that excites it, and what it does to
other suggestions and the refit. Backlash lives in `backlash.py` with its refit step. `TORQUE_GAIN`
is not in the library: `fit friction` fits a motor torque-gain error from window means
(identification.torque_gain), but diagnose advises on it as on an effect (`ADVISED`).
"""

from __future__ import annotations

import math

import numpy as np

from .backlash import BACKLASH
from .core import Effect, Experiment, Param
from .core import excitation_record as _excitation

#: the quick variant of the sine sweep (simulated rig) that still excites the dynamic effects
QUICK_SWEEP = {"T_sweep": "8.0", "t_fade": "0.5", "t_pre": "0.5", "t_post": "0.5"}
#: Nm RMS: the torque a plausible error of a dynamic effect would leave in sliding must exceed
#: diagnose's minimum RMS removed (0.5 mNm) for the logs to tell it
MIN_ABS = 0.5e-3


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if len(x) else 0.0

# ---------------------------------------------------------------------------------------------------
# stribeck


#: exponent of the gross-sliding gate |u|^m of the Stribeck term. In LuGre (eq. 2a) the level g(omega)
#: enters only through the bristle saturation, dz/dt = omega - sigma0 |omega| z / g(omega): right after
#: a reversal the bristles deflect elastically (friction sigma0 z, independent of g) and the raised
#: level shows only as z nears saturation, |u| -> 1. With u = 1 - 2 exp(-s/z_ss) after a reversal
#: (s: travel), |u|^8 is 0.43 at 3 and 0.9 at 5 presliding angles: the same gross-sliding criterion as
#: the fit's sliding samples (effect_fit.TRAVEL_ZSS = 5), where the gate is 1.
STRIBECK_GATE = 8
#: rad/s  steady sliding below this speed excites the rise (omega_s = 2 rad/s: exp(-(1.5/2)^2) = 57 %
#:        of it; a 2 rad/s window with its speed noise does not count)
LOW_SPEED = 1.5
MIN_LOW_BLOCKS = 100          # blocks (0.8 s at 8 ms) of steady sliding below LOW_SPEED


class Stribeck(Effect):
    name = "stribeck"
    summary = "static friction above the Coulomb level at low speed (eq. 2b)"
    doc = ("At very low sliding speed the lubricant film in the ball screw and the rack guide has not "
           "built up, so the contacts are in boundary lubrication and the friction is higher than at "
           "speed; as speed grows the level falls to the Coulomb value. The paper found this "
           "Stribeck rise small and neglected it (T_s = T_c in eq. 2b); this effect puts it back as a "
           "rise dTs (per direction) that decays with the Stribeck speed omega_s. As in LuGre (eq. 2a) "
           "the raised level acts only once the bristles have deflected to saturation after a "
           "reversal (gate |u|^8), not in presliding, where the friction is the bristle spring. The "
           "level follows the speed's magnitude low-passed at 10 Hz (the band of the 1-mass model): "
           "above it the rotor speed is not the sliding speed at the nut, and a level that followed "
           "it sample by sample added noise to the estimate (measured at 0.5-4 rad/s on the mismatch "
           "world: 10-50 Hz error 13 -> 24 N, rack-force RMS 50.7 N instead of 40.8 N). The magnitude, "
           "not the signed speed: low-passed, a fast oscillation's signed speed looks slow and lags, "
           "and the raised level then acted while the rotor slid fast (an independent rig's held-out "
           "sweep, its logs aligned by a 2 ms ECU delay they did not have: 16.4 N after the refit "
           "against 11.6 N before it; with the magnitude 12.2 N).")
    equation = ("T_extra = (u+ dTs_pos + u- dTs_neg) * exp(-(omega_slow / omega_s)^2) * |u|^8   [eq. 2b: T_s - T_c; "
                "|u|^8: the raised level acts once the bristles saturate, not in presliding; omega_slow: "
                "|omega_rot| low-passed at 10 Hz]")
    params = [
        Param("dTs_pos", "Nm", 0.0, "0.01..0.1", doc="static-minus-Coulomb level, omega_rot >= 0"),
        Param("dTs_neg", "Nm", 0.0, "0.01..0.1", doc="static-minus-Coulomb level, omega_rot < 0"),
        Param("omega_s", "rad/s", 2.0, "0.5..10", bounds=(0.05, 60.0), linear=False,
              grid=(0.3, 0.6, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 18.0), doc="Stribeck speed"),
    ]
    uses = ("omega_rot",)
    hint = ("the residual is largest at low speed and has the sign of the speed in both directions: "
            "static friction rises above the Coulomb level at low speed")
    friction_level = True
    experiment = Experiment("low-speed-grid", {}, {"preloads": "[0.0, 1500.0, 3000.0]",
                                                   "omega_rot": "[0.4, 0.8, 1.5, 3.0]",
                                                   "t_measure": "0.5", "t_return": "1.0"})
    breaks_confound = True

    def columns_of(self, sig, nl):
        e = np.exp(-(sig["abs_omega_slow"] / max(nl["omega_s"], 1e-6)) ** 2) * np.abs(sig["u"]) ** STRIBECK_GATE
        return {"dTs_pos": sig["u_pos"] * e, "dTs_neg": sig["u_neg"] * e}

    def excitation_of(self, data):
        low = int((np.abs(data.sliding("omega_rot")) < LOW_SPEED).sum())
        return _excitation(low, MIN_LOW_BLOCKS, f"{low} blocks ({low * data.block_s:.1f} s) of steady sliding "
                                                f"below {LOW_SPEED} rad/s (needs {MIN_LOW_BLOCKS})")


STRIBECK = Stribeck()

# ---------------------------------------------------------------------------------------------------
# position_friction


MIN_X_SPAN = 0.5     # share of x_r_max the sliding rack must cover


class PositionFriction(Effect):
    name = "position_friction"
    summary = "friction level varying with rack position (rack bending, guide preload, pinion mesh)"
    doc = ("The rack is not perfectly straight and the yoke (rack guide) preload, the pinion mesh and "
           "the ball-nut contact change along the travel, so the friction level depends on where the "
           "rack is. The term is a cubic polynomial in the normalised rack position x_n = x_r/x_r_max "
           "multiplying the friction direction: odd terms for a level that grows towards one end, the "
           "even term for friction that rises (or falls) towards both ends.")
    equation = "T_extra = u * (c1 x_n + c2 x_n^2 + c3 x_n^3),  x_n = x_r / x_r_max"
    params = [
        Param("c1", "Nm", 0.0, "-0.05..0.05", doc="linear position gain"),
        Param("c2", "Nm", 0.0, "-0.1..0.1", doc="quadratic (symmetric) position gain"),
        Param("c3", "Nm", 0.0, "-0.05..0.05", doc="cubic position gain"),
    ]
    uses = ("x_r", "omega_rot")
    hint = ("the residual follows the rack position and has the sign of the speed: the friction level "
            "changes along the rack travel")
    friction_level = True
    # long strokes cannot be made short: no quick variant (a quick investigation lists it, runs none)
    experiment = Experiment("preload-id", {"omega_rot": "[5.0, 40.0]", "t_measure": "1.5"}, None)

    def columns_of(self, sig, nl):
        x = sig["x_n"]
        return {"c1": sig["u"] * x, "c2": sig["u"] * x * x, "c3": sig["u"] * x * x * x}

    def excitation_of(self, data):
        x = data.sliding("x_r")
        if x is None:
            return None
        cover = float(np.nanmax(np.abs(x)) / data.constant("x_r_max")) if len(x) else 0.0
        return _excitation(cover, MIN_X_SPAN, f"sliding rack reaches {100 * cover:.0f} % of x_r_max "
                                              f"(needs {100 * MIN_X_SPAN:.0f} %)")


POSITION_FRICTION = PositionFriction()

# ---------------------------------------------------------------------------------------------------
# rotor_angle_ripple


MIN_REVS = 2.0       # rotor revolutions in sliding


class RotorAngleRipple(Effect):
    name = "rotor_angle_ripple"
    summary = "cogging torque periodic in the rotor angle"
    doc = ("A permanent-magnet motor has a cogging torque from the magnets pulling at the stator teeth "
           "(and a ripple from non-sinusoidal back-EMF) that repeats with the rotor angle and is not "
           "part of the torque the ECU reports. It adds a periodic torque on the rotor; `order` is the "
           "number of periods per rotor revolution (for cogging the least common multiple of slots "
           "and poles, for ripple 6 x pole pairs) and is found by search over integers.")
    equation = "T_extra = a_cos cos(n phi_rot) + a_sin sin(n phi_rot),  n = order"
    params = [
        Param("a_cos", "Nm", 0.0, "0..0.05", doc="cogging amplitude, cosine part"),
        Param("a_sin", "Nm", 0.0, "0..0.05", doc="cogging amplitude, sine part"),
        Param("order", "1/rev", 6.0, "1..60", bounds=(1, 200), linear=False, integer=True,
              grid=tuple(float(k) for k in range(1, 61)), doc="periods per rotor revolution"),
    ]
    uses = ("phi_rot",)
    hint = "the residual is periodic in the rotor angle: cogging / torque ripple of the motor"
    experiment = Experiment("preload-id", {"omega_rot": "[2.0, 5.0, 20.0]"},
                            {"preloads": "[0.0, 1500.0]", "omega_rot": "[2.0, 5.0, 20.0]", "reps": "1",
                             "t_measure": "0.4", "t_return": "1.0"})

    def columns_of(self, sig, nl):
        ph = float(round(nl["order"])) * sig["phi_rot"]
        return {"a_cos": np.cos(ph), "a_sin": np.sin(ph)}

    def excitation_of(self, data):
        revs = float(np.abs(data.sliding("omega_rot")).sum() * data.block_s / (2 * math.pi))
        return _excitation(revs, MIN_REVS, f"{revs:.1f} rotor revolutions in sliding (needs {MIN_REVS:.0f})")


RIPPLE = RotorAngleRipple()

# ---------------------------------------------------------------------------------------------------
# signal_delay


#: The low-speed grid holds its speed in closed loop on `omega_rot`; its default bandwidth is set for
#: the rig's usual loop delay (procedures/low_speed_grid.py: ECU speed filter 2 ms, one tick, motor
#: delay 0.5 ms and lag 1.5 ms). With `omega_rot` late by d the loop has d more delay, and at 40 Hz it
#: oscillates (measured with 4 ms on the simulated mismatch world: 31 rad/s RMS speed error; 20 Hz
#: held). A suggested grid then gets the bandwidth that keeps the crossover's phase lag,
#: f_c = LSG_BANDWIDTH * LSG_LOOP_DELAY / (LSG_LOOP_DELAY + d), 21 Hz for 4 ms.
LSG_BANDWIDTH = 40.0      # Hz
LSG_LOOP_DELAY = 4.5e-3   # s
LATE_MIN = 1e-3           # s    a named late omega_rot below this leaves the bandwidth as it is


def lsg_bandwidth(rows: list[dict]) -> float | None:
    """The low-speed grid's bandwidth for a named `signal_delay` among diagnose's candidate `rows`
    with `omega_rot` its late signal (see LSG_BANDWIDTH); None: the default holds."""
    row = next((r for r in rows if r["name"] == SignalDelay.name and r.get("named")), None)
    d = float((row or {}).get("params", {}).get("d_omega_rot", 0.0))
    if row is None or d < LATE_MIN or d < max(row["params"].values()):
        return None
    return round(LSG_BANDWIDTH * LSG_LOOP_DELAY / (LSG_LOOP_DELAY + d))


class SignalDelay(Effect):
    name = "signal_delay"
    summary = "one ECU signal late against the others (filter or bus delay)"
    doc = ("An ECU signal that passes a longer filter chain or a slower CAN message than the others "
           "arrives late, so the torque balance of eq. (1d) combines values from different instants "
           "(the paper's 'time synchronisation' module fixes exactly this). The estimator predicts "
           "the late signal forward by its delay with a filtered derivative, s(t + d) = s(t) + d ds/dt, "
           "which is causal and good while d is small against the signal's time scale. One delay is "
           "fitted per signal (T_em, T_sen, omega_rot; a late omega_rot shows through the inertia "
           "term J_1m domega); the largest names the late signal.")
    equation = "T_extra = -d_T_em dT_em/dt - r d_T_sen dT_sen/dt + J_1m d_omega_rot d2omega/dt2"
    params = [
        Param("d_T_em", "s", 0.0, "0.001..0.02", bounds=(0.0, 0.04), doc="delay of T_em against the other signals"),
        Param("d_T_sen", "s", 0.0, "0.001..0.02", bounds=(0.0, 0.04), doc="delay of T_sen against the other signals"),
        Param("d_omega_rot", "s", 0.0, "0.001..0.02", bounds=(0.0, 0.04),
              doc="delay of omega_rot against the other signals (acts through J_1m domega)"),
    ]
    uses = ("T_em", "T_sen", "omega_rot")
    hint = ("the residual follows the rate of change of a torque signal, i.e. it leads or lags the "
            "torque: one signal is late against the others")
    corrects_signals = True
    experiment = Experiment("sine-sweep", {}, QUICK_SWEEP)

    def columns_of(self, sig, nl):
        # a signal s that arrives d late: s_true(t) = s(t + d) ~ s(t) + d ds/dt (first order prediction,
        # causal filtered derivative), so T_1m is short by d dT_em/dt (+ r d dT_sen/dt); as T_extra:
        return {"d_T_em": -sig["dT_em"], "d_T_sen": -sig["r"] * sig["dT_sen"],
                "d_omega_rot": sig["J_1m"] * sig["ddomega"]}

    def estimator_term_of(self, sig, p):
        """The torque delays act through T_extra; a late omega_rot is predicted forward instead
        (`corrections_of`: the observer needs phi_rot and omega_rot of one instant)."""
        return -p["d_T_em"] * sig["dT_em"] - p["d_T_sen"] * sig["r"] * sig["dT_sen"]

    def corrections_of(self, sig, p):
        """omega_rot predicted forward by its delay, only while moving (at standstill the derivative
        is speed noise)."""
        if not p["d_omega_rot"] > 0:
            return {}
        return {"omega_rot": sig["omega_rot"] + p["d_omega_rot"] * sig["domega"] * (sig["abs_omega"] > 0.5)}

    def excitation_of(self, data):
        """What a 2 ms delay of T_em (the ECU filter's order) would leave in sliding."""
        dte = data.sliding("dT_em")
        if dte is None:
            return None
        td = 2e-3 * _rms(dte)
        return _excitation(td, MIN_ABS, f"a 2 ms delay of T_em leaves {1e3 * td:.2f} mNm RMS in sliding "
                                        f"(needs {1e3 * MIN_ABS} mNm)")

    def experiment_changes_of(self, procedure, row):
        bw = lsg_bandwidth([row]) if procedure == "low-speed-grid" else None
        if bw is None:
            return None
        return {"bandwidth": f"{bw:g}"}, (f"omega_rot is late (signal_delay): the speed loop at {bw:g} Hz keeps "
                                          "the default's phase lag at its crossover")

    def cautions_of(self, params, row, named):
        """A late omega_rot reaches the rack-force estimate only through a speed the estimator's
        friction may not use."""
        delay = row["params"]
        late = max(delay, key=delay.get) if delay else ""
        if self.name not in named or late != "d_omega_rot" or params.estimator.friction_speed == "measured":
            return []
        return [f"signal_delay: omega_rot is late ({1e3 * delay[late]:.1f} ms), but the estimator's friction "
                f"speed follows its observer (estimator.friction_speed = "
                f"\"{params.estimator.friction_speed}\"), which leans on phi_rot: the refit can lower the "
                "rack-force error only as far as the late speed reaches it (measured on the simulated "
                "mismatch world, 4 and 12 ms: 6 % and 4 %); with friction_speed = \"measured\" it matters"]


DELAY = SignalDelay()

# ---------------------------------------------------------------------------------------------------
# friction_drift


MIN_TEMP_SPAN = 5.0  # degC in sliding


class FrictionDrift(Effect):
    name = "friction_drift"
    summary = "friction level changing with temperature (or run time) over a run"
    doc = ("The grease in the ball screw and the rack guide thins as the steering gear warms up (and "
           "thickens as it cools), so the whole static friction level scales with temperature. With a "
           "logged temperature `temp` the level is T_fs (1 + alpha (temp - theta_ref)); without it, the "
           "time since the start of the run stands in for warm-up. theta_ref is the mean of the fit "
           "data and kept fixed; the baseline absorbs the level at theta_ref. T_fs_ref is eq. (3) with "
           "the parameters of the params file the fit starts from.")
    equation = "T_extra = alpha * u * T_fs,ref(omega, F_r) * (theta - theta_ref),  theta = temp (or t)"
    params = [
        Param("alpha", "1/degC", 0.0, "-0.02..0", doc="relative friction change per degree (per s without temp)"),
        Param("theta_ref", "degC", 25.0, "20..40", fixed=True, doc="reference temperature (or time)"),
    ]
    uses = ("temp", "omega_rot", "F_r")
    hint = ("the residual drifts with temperature (or time) and has the sign of the speed: the "
            "friction level changes as the gear warms up or cools down")
    friction_level = True
    # no procedure heats the gear, so a small temperature span needs a longer or warmer session; a
    # random schedule still separates the drift from the preload order, and from any regressor that
    # follows the schedule (the load of load_quadratic as much as kr's)
    experiment = Experiment("preload-id", {"order": "random"},
                            {"preloads": "[0.0, 1500.0, 3000.0]", "omega_rot": "[5.0, 20.0]", "order": "random",
                             "reps": "1", "t_settle": "0.2", "t_measure": "0.4", "t_return": "1.0"})
    breaks_confound = True
    breaks_any = True
    no_procedure_excites = True

    def columns_of(self, sig, nl):
        return {"alpha": sig["u"] * sig["T_fs_ref"] * (sig["theta"] - nl.get("theta_ref", 0.0))}

    def fixed_values_of(self, sig):
        th = np.asarray(sig["theta"], float)
        return {"theta_ref": float(np.mean(th)) if th.size else 0.0}

    def excitation_of(self, data):
        temp = data.sliding("temp")
        if temp is None or not np.isfinite(temp).any():
            return None   # no temperature logged: the time stands in, which every run spans
        span = float(np.nanmax(temp) - np.nanmin(temp))
        return _excitation(span, MIN_TEMP_SPAN, f"temperature span {span:.1f} degC in sliding "
                                                f"(needs {MIN_TEMP_SPAN} degC)")


DRIFT = FrictionDrift()

# ---------------------------------------------------------------------------------------------------
# load_quadratic


MIN_LOAD_LEVELS = 3  # distinct |F_r| levels in sliding
LOAD_BIN = 250.0     # N   the width of a load level


class LoadQuadratic(Effect):
    name = "load_quadratic"
    summary = "friction rising faster than linearly with the rack load"
    doc = ("Eq. (3) takes the friction as linear in the load |F_r|. At high load the ball-screw "
           "contacts and the rack yoke deform (Hertzian contact) and the contact area and the "
           "friction grow faster than the normal force, so the static map curves upwards. The term "
           "adds a quadratic load gain per speed direction.")
    equation = "T_extra = (u+ kq_pos + u- kq_neg) * F_r^2"
    params = [
        Param("kq_pos", "Nm/N^2", 0.0, "1e-9..2e-8", doc="quadratic load gain, omega_rot >= 0"),
        Param("kq_neg", "Nm/N^2", 0.0, "1e-9..2e-8", doc="quadratic load gain, omega_rot < 0"),
    ]
    uses = ("F_r", "omega_rot")
    hint = ("the residual grows with the square of the rack load and has the sign of the speed: "
            "friction rises faster than linearly with load")
    friction_level = True
    experiment = Experiment("preload-id", {}, {"preloads": "[0.0, 750.0, 1500.0, 2250.0, 3000.0]",
                                               "omega_rot": "[5.0, 20.0]", "reps": "1", "t_measure": "0.4",
                                               "t_return": "1.0"})

    def columns_of(self, sig, nl):
        F2 = sig["abs_F"] ** 2
        return {"kq_pos": sig["u_pos"] * F2, "kq_neg": sig["u_neg"] * F2}

    def excitation_of(self, data):
        F = data.sliding("F_r")
        lev = len(np.unique(np.round(np.abs(F) / LOAD_BIN))) if len(F) else 0
        return _excitation(lev, MIN_LOAD_LEVELS, f"{lev} load levels |F_r| ({LOAD_BIN:.0f} N bins) in sliding "
                                                 f"(needs {MIN_LOAD_LEVELS})")


LOAD_QUADRATIC = LoadQuadratic()

# ---------------------------------------------------------------------------------------------------
# inertia_error


class InertiaError(Effect):
    name = "inertia_error"
    summary = "true 1-mass inertia J_1m differs from the nominal one (eq. 1b)"
    doc = ("J_1m of eq. (1b) sums the rack mass, wheels, rotor and ball screw reduced to the motor "
           "side; a wrong ratio, a heavier rotor or tie rods left out make the true inertia differ. "
           "The error shows as a residual proportional to the rotor acceleration (only in dynamic "
           "runs). The fitted dJ is added to J_1m, so the estimator's observer (eq. 6-9) uses the "
           "corrected inertia; it adds no T_extra.")
    equation = "T_extra = dJ * domega_rot/dt  (fit);  J_1m <- J_1m + dJ  (estimator)"
    params = [Param("dJ", "kg m^2", 0.0, "+-3e-5", doc="inertia error, motor side")]
    uses = ("omega_rot",)
    hint = "the residual is proportional to the rotor acceleration: the inertia J_1m is off"
    changes_params = True
    experiment = Experiment("sine-sweep", {}, QUICK_SWEEP)

    def columns_of(self, sig, nl):
        return {"dJ": sig["domega"]}

    def estimator_term_of(self, sig, p):
        return np.zeros(len(sig["t"]))

    def updated_params_of(self, eps, p):
        J = float(eps.mechanics.J_1m + p["dJ"])
        if not J > 0:
            return eps
        return eps.model_copy(update={"mechanics": eps.mechanics.model_copy(update={"J_1m": J})})

    def excitation_of(self, data):
        """What a 10 % inertia error would leave in sliding."""
        tin = 0.1 * data.constant("J_1m") * _rms(data.sliding("domega"))
        return _excitation(tin, MIN_ABS, f"a 10 % inertia error leaves {1e3 * tin:.2f} mNm RMS in sliding "
                                         f"(needs {1e3 * MIN_ABS} mNm)")


INERTIA = InertiaError()

# ---------------------------------------------------------------------------------------------------
# torque_offset


class TorqueOffset(Effect):
    name = "torque_offset"
    summary = "constant offset of the torque sensor (or of the reported motor torque)"
    doc = ("A torsion-bar sensor that reads a non-zero torque with no torque applied (zero drift of "
           "the bridge amplifier, a mounting preload) or a motor-torque estimate with a current "
           "offset biases T_1m by a constant. While sliding it looks exactly like a shift of k0+ "
           "against k0-, so it is identified by the zero check of preload-id: at rest with the "
           "steering wheel released, the override off and no linear-motor force the column carries "
           "no torque, so the sensor reads its offset (the baseline predicts zero there).")
    equation = ("T_extra = r T_sen_offset  (the measured T_1m is too large by this; a T_em offset c "
                "is the same term with T_sen_offset = c / r)")
    params = [
        Param("T_sen_offset", "Nm", 0.0, "+-0.5", bounds=(-1.0, 1.0), doc="torque-sensor offset (steering-column side)"),
    ]
    uses = ("T_sen", "T_em")
    hint = "the residual is a constant torque in both directions: a torque-sensor offset"
    shows_at_rest = True
    experiment = Experiment("preload-id", {"t_zero": "1.0"},
                            {"preloads": "[0.0, 3000.0]", "omega_rot": "[5.0]", "t_zero": "1.0", "reps": "1",
                             "t_measure": "0.4", "t_return": "1.0"})
    breaks_confound = True

    def columns_of(self, sig, nl):
        return {"T_sen_offset": np.full(len(sig["t"]), sig["r"])}

    def rest_columns_of(self, sig, nl):
        """Zero check: the reading r * T_sen at rest with the wheel free is r * T_sen_offset."""
        return self.columns_of(sig, nl)

    def excitation_of(self, data):
        z = data.zero_blocks
        return _excitation(z, 1, f"{z} zero-check blocks (at rest, wheel free, no force): without them "
                                 "a sensor offset is a shift of k0+ against k0-")


OFFSET = TorqueOffset()

# ---------------------------------------------------------------------------------------------------
# torque_gain (advised on, not in the library)

NEG_F = 100.0          # N     a preload counts as negative below -NEG_F
MIN_NEG_SHARE = 0.05   #       share of sliding blocks with F_r < -NEG_F


class TorqueGain(Effect):
    """Not a model term of the library: the torque-gain error is fitted from the constant-speed
    windows by `fit friction` (identification.torque_gain), which needs both load signs."""

    name = "torque_gain"
    summary = "the motor applies (1 + e) T_em where the ECU reports T_em"
    equation = "T_extra = e T_em"
    uses = ("T_em", "F_r")
    experiment = Experiment("preload-id", {"preloads": "[-3000.0, -1500.0, 0.0, 1500.0, 3000.0]", "order": "random"},
                            {"preloads": "[-3000.0, 0.0, 3000.0]", "omega_rot": "[5.0, 20.0]", "order": "random",
                             "reps": "1", "t_settle": "0.2", "t_measure": "0.4", "t_return": "1.0"})
    breaks_confound = True

    def excitation_of(self, data):
        F = data.sliding("F_r")
        sh = float((F < -NEG_F).mean()) if len(F) else 0.0
        return _excitation(sh, MIN_NEG_SHARE,
                           f"{100 * sh:.1f} % of the sliding blocks under a negative load F_r < -{NEG_F:.0f} N "
                           f"(needs {100 * MIN_NEG_SHARE:.0f} %): with one load sign a torque-gain error "
                           "scales like kr+ against kr-")


TORQUE_GAIN = TorqueGain()

BUILTIN: list[Effect] = [STRIBECK, POSITION_FRICTION, RIPPLE, DELAY, DRIFT, LOAD_QUADRATIC, INERTIA,
                         BACKLASH, OFFSET]
#: the built-in effects and the torque-gain error in the order diagnose reports what the logs do not
#: excite (its text and JSON keep this order); a user's effects follow them
ADVISED: list[Effect] = [STRIBECK, BACKLASH, TORQUE_GAIN, DRIFT, OFFSET, POSITION_FRICTION, RIPPLE,
                         LOAD_QUADRATIC, INERTIA, DELAY]
