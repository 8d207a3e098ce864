"""Measuring windows for static friction identification (paper, "Measurement and Identification of
Friction Model").

A measuring window is a stretch of a log where the rotor turns at constant speed under a constant
rack preload. In such a window the 1-mass balance of paper eq. (1d) gives the friction torque

    T_f = T_1m - F_r / i_APA - J_1m * domega_rot/dt          (eq. 1d solved for T_f)
    T_1m = T_em + (i_pi / i_APA) * T_sen                      (eq. 1a)

(`measured.measured_friction`, on the log as `measured.read_log` reads it, F_r aligned by the ECU
filter delay as in every other fit).

Windows come from the procedure events when the log has them (docs/reference/log-format.md: a `step` event with
`phase = "measure"` opens a window that lasts until the next `step` event), otherwise from the
signals alone (imported CSV/MDF/MAT logs): plateaus where the *mean* speed holds at a steady rack
force (`identification.plateaus`: a ripple of the sample speed is allowed, a reversal, a drift or a
transient is not). Either way, transients are trimmed by the same rule (a window opens `settle` after
the speed reaches its level and spans whole periods of any ripple; an event window is clipped to
that plateau), so that a log and its CSV export give (nearly) the same samples, and windows that are
too short, not at constant speed or preload, at standstill, reversing or in stick-slip, near a rack
end stop or overlapping a fault are discarded (each rejection is counted by reason, and recorded
with its speed and load in `WindowSet.dropped`).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter1d

from epsrig.errors import EpsrigError
from estimator.params import Mechanics

from .measured import align, ecu_delay_of, measured_friction, read_log
from .plateaus import find_plateaus, mean_holds, true_runs

#: signals every friction fit needs (eq. 1); `x_r` is used for the end-stop check when present
REQUIRED = ("T_sen", "T_em", "omega_rot", "F_r")
OPTIONAL = ("x_r", "phi_rot")
#: procedures whose logs are dynamic (no constant-speed windows): left out of the static map
DYNAMIC_PROCEDURES = ("sine-sweep", "step", "freq-response", "torque-injection")


@dataclass
class Settings:
    """Window detection and acceptance settings (SI units)."""

    min_duration: float = 0.25     # s      shortest usable window (after trimming)
    trim: float = 0.05             # s      cut from each end of an event window (filter delays)
    omega_min: float = 0.3         # rad/s  below: standstill / creep (presliding, not the static map)
    target_tol: float = 0.1        # 1      event windows: mean speed within this of the target
    spread_outlier: float = 4.0    # 1      reject spread > this x the median spread (stick-slip)
    # the mean speed of a window's two halves may differ by omega_rel_tol |omega| + omega_abs_tol: the
    # levels of a preload grid are 2x or more apart, so 5 % tells a level from a transient between
    # two, and a 5 % drift moves kw |omega| (under 10 % of the friction level) by < 0.5 % of the level
    omega_rel_tol: float = 0.05    # 1
    omega_abs_tol: float = 0.05    # rad/s  (the creep speed omega_min / 6: the speed sensor's resolution)
    F_rel_tol: float = 0.03        # 1      allowed std of smoothed rack force relative to its mean
    F_abs_tol: float = 15.0        # N      ... plus this absolute allowance
    x_r_margin: float = 0.03       # 1      reject when |x_r| > (1 - margin) * x_r_max
    smooth: float = 0.05           # s      moving-average length of the speed (level, crossings) and force
    steady_len: float = 0.2        # s      rolling window of the preload steadiness test
    settle: float = 0.2            # s      both routes: a window opens this long after the speed reached
                                   #        its level (overshoot of the speed hold, the bristles' state)
    recover_partial: bool = False  # event windows not steady throughout: keep their settled stretch
                                   # (off: such short post-breakaway stretches bias the CIs slightly)
    n_batches: int = 10            # batch means for the standard error of a window mean


@dataclass
class Window:
    """One measuring window (all values SI, signed as logged)."""

    t0: float
    t1: float
    i0: int
    i1: int
    omega: float          # rad/s  mean omega_rot, weighted by omega (the speed of the work-weighted T_f)
    F: float              # N      mean F_r (load), weighted by omega
    T_f: float            # Nm     friction torque, eq. (1d), per radian of travel (`_stats`); sign of omega
    spread: float         # Nm     standard deviation of the per-sample T_f
    se: float             # Nm     standard error of T_f (batch means: honours autocorrelation)
    count: int            # samples
    source: str           # "events" or "signals"
    T_em: float = math.nan  # Nm   mean reported motor torque (the regressor of a torque-gain error)
    omega_target: float | None = None
    F_target: float | None = None
    rep: int | None = None
    log: str = ""

    @property
    def direction(self) -> int:
        return 1 if self.omega >= 0 else -1

    @property
    def T_fs(self) -> float:
        """Static friction level as a positive magnitude (eq. 3 left-hand side)."""
        return self.direction * self.T_f

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class WindowSet:
    windows: list[Window]
    rejected: Counter = field(default_factory=Counter)
    source: str = ""
    notes: list[str] = field(default_factory=list)
    #: (omega_rot, F_r, reason) of every rejected candidate at a speed (`static_map.dropped_levels`)
    dropped: list[tuple[float, float, str]] = field(default_factory=list)

    def reject(self, why: str, omega: float = math.nan, F: float = math.nan) -> None:
        self.rejected[why] += 1
        if math.isfinite(omega) and math.isfinite(F):
            self.dropped.append((float(omega), float(F), why))

    @property
    def n_candidates(self) -> int:
        return len(self.windows) + sum(self.rejected.values())


# ---------------------------------------------------------------------------------------------------
def _fs(t: np.ndarray) -> float:
    if len(t) < 2:
        raise EpsrigError("log has fewer than 2 samples in /signals")
    dt = np.median(np.diff(t))
    if not dt > 0:
        raise EpsrigError("signal time base 't' is not increasing")
    return 1.0 / float(dt)


def domega_dt(t: np.ndarray, omega: np.ndarray, smooth: float = 0.02) -> np.ndarray:
    """Numerical derivative of the (moving-average smoothed) rotor speed, rad/s^2."""
    n = max(1, int(round(smooth * _fs(t))))
    om = uniform_filter1d(np.asarray(omega, float), n, mode="nearest") if n > 1 else omega
    return np.gradient(om, t)


def _batch_se(x: np.ndarray, n_batches: int) -> float:
    """Standard error of the mean of an autocorrelated series by non-overlapping batch means."""
    n = len(x)
    b = min(n_batches, n // 5)
    if b < 2:
        return float(np.std(x, ddof=1) / math.sqrt(max(n, 1))) if n > 1 else float("nan")
    m = n // b
    means = x[: b * m].reshape(b, m).mean(axis=1)
    se_batch = float(np.std(means, ddof=1) / math.sqrt(b))
    se_white = float(np.std(x, ddof=1) / math.sqrt(n))
    return max(se_batch, se_white)


def _stats(sig, T_f, om_s, F_s, i0, i1, mech: Mechanics, st: Settings, source: str,
           faults: np.ndarray) -> tuple[Window | None, str]:
    """Accept or reject the window [i0, i1) and compute its statistics."""
    t = sig["t"]
    if i1 - i0 < 5 or t[i1 - 1] - t[i0] < st.min_duration:
        return None, "too short"
    if faults.size and np.any((faults >= t[i0]) & (faults <= t[i1 - 1])):
        return None, "fault during window"
    om = om_s[i0:i1]
    F = F_s[i0:i1]
    om_raw = sig["omega_rot"][i0:i1]
    om_mean = float(np.mean(om_raw))
    if abs(om_mean) < st.omega_min:
        return None, "standstill"
    if np.any(np.sign(om) != np.sign(om_mean)):
        return None, "speed reverses"
    # a procedure's window is held by the speed controller at its target: its smoothed speed has a
    # small spread. A window found from the signals may carry a ripple (cogging, a torsion bar
    # between the speed-holding robot and the rotor): there the mean speed must hold
    if source == "events":
        steady = np.std(om) <= st.omega_rel_tol * abs(om_mean) + st.omega_abs_tol
    else:
        steady = mean_holds(om_s, sig["omega_rot"], i0, i1, st.omega_rel_tol, st.omega_abs_tol)
    if not steady:
        return None, "speed not constant"
    F_mean = float(np.mean(sig["F_r"][i0:i1]))
    if np.std(F) > st.F_rel_tol * abs(F_mean) + st.F_abs_tol:
        return None, "preload not constant"
    if "x_r" in sig and np.any(np.abs(sig["x_r"][i0:i1]) > (1.0 - st.x_r_margin) * mech.x_r_max):
        return None, "rack near end stop"
    x = T_f[i0:i1]
    if not np.all(np.isfinite(x)):
        return None, "non-finite samples"
    # the window's level is the work against friction per radian of rotor travel, sum(T_f omega) /
    # sum(omega): over whole periods of the speed's modulation a conservative ripple torque (cogging)
    # and the inertia return their work, so neither biases it, while the plain time mean of a cogging
    # torque does not vanish once it modulates the speed (the rotor lingers where it brakes). Eq. (3)
    # weighted the same way holds at the work-weighted speed sum(omega^2) / sum(omega); without a
    # modulation both are the plain means
    wgt = om_raw / np.sum(om_raw) * len(om_raw) if source != "events" else np.ones(len(om_raw))
    xw = x * wgt
    w = Window(t0=float(t[i0]), t1=float(t[i1 - 1]), i0=int(i0), i1=int(i1),
               omega=float(np.mean(om_raw * wgt)), F=float(np.mean(sig["F_r"][i0:i1] * wgt)),
               T_f=float(np.mean(xw)), spread=float(np.std(x, ddof=1)), se=_batch_se(xw, st.n_batches),
               count=int(i1 - i0), source=source, T_em=float(np.mean(sig["T_em"][i0:i1] * wgt)))
    return w, ""


def _smoothed(sig, st: Settings):
    n = max(1, int(round(st.smooth * _fs(sig["t"]))))
    om_s = uniform_filter1d(np.asarray(sig["omega_rot"], float), n, mode="nearest")
    F_s = uniform_filter1d(np.asarray(sig["F_r"], float), n, mode="nearest")
    return om_s, F_s


def _fault_times(events) -> np.ndarray:
    return np.array([e["t"] for e in events or () if e.get("kind") in ("fault", "abort", "safe_state")],
                    float)


def windows_from_events(sig: dict[str, np.ndarray], events: list[dict], mech: Mechanics,
                        st: Settings | None = None) -> WindowSet:
    """Windows from procedure events: a `measure` step until the next `step` event."""
    st = st or Settings()
    t = sig["t"]
    steps = sorted((e for e in events if e.get("kind") == "step"), key=lambda e: e["t"])
    faults = _fault_times(events)
    T_f = measured_friction(sig, mech)
    om_s, F_s = _smoothed(sig, st)
    runs = _settled_runs(_steady_mask(sig, mech, st, om_s, F_s), st, _fs(t))
    out = WindowSet([], Counter(), "events")
    for k, e in enumerate(steps):
        p = e.get("params") or {}
        if p.get("phase") != "measure":
            continue
        ta = float(e["t"]) + st.trim
        tb = (float(steps[k + 1]["t"]) if k + 1 < len(steps) else float(t[-1])) - st.trim
        # a fault ends a window early: the samples after it are not a measurement
        later = faults[faults >= e["t"]]
        if later.size:
            tb = min(tb, float(later[0]) - st.trim)
        i0, i1 = np.searchsorted(t, ta), np.searchsorted(t, tb, side="right")
        w, why = _stats(sig, T_f, om_s, F_s, i0, i1, mech, st, "events", np.array([]))
        if w is not None or (st.recover_partial and why in (
                "speed not constant", "preload not constant", "speed reverses", "standstill")):
            # the same trimming as windows_from_signals: keep the part of the window inside a plateau
            # (after a reversal the speed or the friction may still be settling when the procedure
            # opens the window; recover_partial: the speed reached its target late in the window,
            # e.g. breaking away from a reversal under high load)
            a2, b2 = _clip_to_runs(runs, i0, i1)
            w2, why2 = _stats(sig, T_f, om_s, F_s, a2, b2, mech, st, "events", np.array([]))
            if w2 is None and why2 == "too short":
                why2 = "not settled"
            w, why = w2, (why2 if w is not None or w2 is not None else why)
        om_t, F_t = _float_or_none(p.get("omega_rot_target")), _float_or_none(p.get("F_preload"))
        if w is None:
            out.reject(why, *((om_t, F_t) if om_t is not None and F_t is not None else ()))
            continue
        w.omega_target, w.F_target = om_t, F_t
        w.rep = int(p["rep"]) if p.get("rep") is not None else None
        if w.omega_target is not None and abs(w.omega - w.omega_target) > (
                st.target_tol * abs(w.omega_target) + st.omega_abs_tol):
            out.reject("speed off target", w.omega, w.F)  # e.g. still breaking away from a reversal
            continue
        out.windows.append(w)
    return _reject_outliers(out, st)


def _reject_outliers(ws: WindowSet, st: Settings) -> WindowSet:
    """Drop windows whose friction spread is far above the typical one: stick-slip, breakaway or a
    disturbance inside the window (the torque then is not a static friction level)."""
    if len(ws.windows) >= 5:
        med = float(np.median([w.spread for w in ws.windows]))
        keep = []
        for w in ws.windows:
            if w.spread <= st.spread_outlier * med:
                keep.append(w)
            else:
                ws.reject("friction spread outlier", w.omega, w.F)
        ws.windows = keep
    return ws


def _float_or_none(v) -> float | None:
    try:
        return None if v is None else float(v)
    except (TypeError, ValueError):
        return None


def _rolling_std(x: np.ndarray, n: int) -> np.ndarray:
    m = uniform_filter1d(x, n, mode="nearest")
    m2 = uniform_filter1d(x * x, n, mode="nearest")
    return np.sqrt(np.maximum(m2 - m * m, 0.0))


def windows_from_signals(sig: dict[str, np.ndarray], mech: Mechanics, st: Settings | None = None,
                         events: list[dict] | None = None) -> WindowSet:
    """Windows from the signals alone: the plateaus of `identification.plateaus` (the mean speed
    holds over whole periods of any ripple, no stick-slip) at a steady preload, each accepted or
    rejected by the tests of every window (`_stats`)."""
    st = st or Settings()
    om_s, F_s = _smoothed(sig, st)
    T_f = measured_friction(sig, mech)
    faults = _fault_times(events)
    out = WindowSet([], Counter(), "signals")
    for p in _plateaus(sig, mech, st, om_s, F_s):
        w, why = (None, p.why) if p.why else _stats(sig, T_f, om_s, F_s, p.a, p.b, mech, st, "signals", faults)
        if w is None:
            out.reject(why, *((p.omega, p.F) if why != "too short" else ()))
        else:
            out.windows.append(w)
    return _reject_outliers(out, st)


def _settled_runs(steady: np.ndarray, st: Settings, fs: float) -> list[tuple[int, int]]:
    """[a, b) of the settled part of every run of steady samples at least `min_duration` long.

    The centred rolling test already ends a run steady_len/2 before a transition; `smooth` is cut at
    both ends on top (the moving average spreads the transition by that much) and `settle` more at
    the start: after the speed transient (acceleration, a reversal's torsion-bar wind-up and
    breakaway) the speed loop and the friction need a moment to become stationary. The settle cut
    stops where it would leave less than `min_duration` (short procedure presets: the last
    `min_duration` of the run is kept). Shorter runs are no candidates at all: short steady blips
    are everywhere in a transient."""
    cut = max(1, int(round(st.smooth * fs)))
    lead = cut + int(round(st.settle * fs))
    keep = int(math.ceil(st.min_duration * fs)) + 1  # samples of the shortest usable window
    out = []
    for a, b in true_runs(steady):
        if (b - a) / fs >= st.min_duration:
            # the settle cut never leaves less than min_duration of a run that has it
            out.append((int(a) + min(lead, max(cut, int(b) - cut - keep - int(a))), int(b) - cut))
    return out


def _clip_to_runs(runs: list[tuple[int, int]], i0: int, i1: int) -> tuple[int, int]:
    """The largest overlap of [i0, i1) with one of the settled runs ((i0, i0) when none)."""
    best = (i0, i0)
    for a, b in runs:
        lo, hi = max(a, i0), min(b, i1)
        if hi - lo > best[1] - best[0]:
            best = (lo, hi)
    return best


def _plateaus(sig, mech: Mechanics, st: Settings, om_s, F_s):
    """The plateaus of the log (`plateaus.find_plateaus`) where the rack force is steady (rolling
    standard deviation over `steady_len` within tolerance) and the rack is clear of its end stops."""
    fs = _fs(sig["t"])
    n = max(3, int(round(st.steady_len * fs)))
    moving = np.abs(uniform_filter1d(om_s, n, mode="nearest")) >= st.omega_min
    ok = _steady(F_s, n, moving, st.F_rel_tol, st.F_abs_tol) & _clear_of_stops(sig, mech, st)
    return find_plateaus(sig["omega_rot"], sig["F_r"], ok, fs, st.omega_min, st.smooth, st.settle,
                         st.min_duration)


def _steady_mask(sig, mech: Mechanics, st: Settings, om_s, F_s) -> np.ndarray:
    """Per-sample steadiness of speed and rack force for the event windows: the rolling standard
    deviation (over `steady_len`, centred) of the smoothed speed and force within the tolerances, the
    speed above standstill and the rack clear of its end stops."""
    fs = _fs(sig["t"])
    n = max(3, int(round(st.steady_len * fs)))
    moving = np.abs(uniform_filter1d(om_s, n, mode="nearest")) >= st.omega_min
    return (moving & _steady(om_s, n, moving, st.omega_rel_tol, st.omega_abs_tol)
            & _steady(F_s, n, moving, st.F_rel_tol, st.F_abs_tol) & _clear_of_stops(sig, mech, st))


def _steady(x_s: np.ndarray, n: int, moving: np.ndarray, rel_tol: float, abs_tol: float) -> np.ndarray:
    """The rolling standard deviation (over n samples, centred) of the smoothed signal within
    rel_tol |rolling mean| + abs_tol, or within 4x its noise floor (its low quantile over the
    `moving` part of the log): a tolerance below what noise alone produces would split every window."""
    sd = _rolling_std(x_s, n)
    floor = float(np.quantile(sd[moving], 0.1)) if moving.any() else 0.0
    return sd <= np.maximum(rel_tol * np.abs(uniform_filter1d(x_s, n, mode="nearest")) + abs_tol, 4.0 * floor)


def _clear_of_stops(sig, mech: Mechanics, st: Settings) -> np.ndarray | bool:
    """The rack clear of its end stops (|x_r| within (1 - x_r_margin) x_r_max; True without x_r)."""
    if "x_r" not in sig:
        return True
    return np.abs(sig["x_r"]) <= (1.0 - st.x_r_margin) * mech.x_r_max


def find_windows(sig: dict[str, np.ndarray], events: list[dict] | None, mech: Mechanics,
                 st: Settings | None = None, log: str = "") -> WindowSet:
    """Windows from events when the log has `measure` steps, otherwise from the signals alone."""
    for name in REQUIRED + ("t",):
        if name not in sig:
            raise EpsrigError(f"{log or 'log'}: signal '{name}' missing (friction fit needs "
                              f"{', '.join(REQUIRED)})")
    has_measure = any(e.get("kind") == "step" and (e.get("params") or {}).get("phase") == "measure"
                      for e in events or ())
    ws = windows_from_events(sig, events, mech, st) if has_measure else windows_from_signals(
        sig, mech, st, events)
    for w in ws.windows:
        w.log = log
    return ws


def is_dynamic(metadata: dict) -> bool:
    """True for a log of a dynamic procedure (sweeps, steps): no static-map windows expected."""
    return str(metadata.get("procedure", "")) in DYNAMIC_PROCEDURES


def log_windows(path: Path | str, mech: Mechanics, st: Settings | None = None) -> tuple[WindowSet, dict]:
    """Read one log and find its measuring windows: (WindowSet, metadata)."""
    lg = read_log(path, REQUIRED, OPTIONAL)
    sig = align(lg.signals, ecu_delay_of(lg.metadata, where=str(path)))
    return find_windows(sig, lg.events, mech, st, log=str(path)), lg.metadata

