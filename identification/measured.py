"""The measured side of every identification: one way to read a log, one time alignment of the load
cell against the ECU, one measured friction torque (paper eq. 1d) with one derivative.

    lg = read_log(path, REQUIRED, OPTIONAL)         # IdentLog: gap-filled signals, events, metadata
    sig = align(lg.signals, ecu_delay)              # F_r, x_r delayed by the ECU filter delay
    T_f = measured_friction(sig, mech)              # eq. (1d) solved for T_f (Nm, motor side)

Used by the static windows (segments), the LuGre fit (lugre_fit), the joint effect fit
(effect_fit), compare and diagnose, so all of them see the same T_f,meas of the same instant.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from estimator.effects.derived import zero_phase_deriv
from estimator.params import Mechanics

#: s  group delay of the ECU signal filter (all ECU signals: T_sen, T_em, omega_rot, phi_rot, temp) that
#: the load cell does not have; F_r and x_r are delayed by it so that eq. (1d) combines one instant.
#: A property of the ECU (reference ECU: 2 ms), so of the rig a log comes from: the delay of a log
#: epsrig recorded on its own rig; other logs carry their own (`ecu_delay_of`). Never assign to it.
ECU_DELAY = 2.0e-3
#: shortest record the zero-phase filters of the identification process: a 4th-order sosfiltfilt
#: pads 15 samples on each side (Savitzky-Golay derivative: 9), so 2 * 15 + 1 with a margin
MIN_SAMPLES = 32
#: the load-cell-side signals (not filtered by the ECU)
LOADCELL_SIDE = ("F_r", "x_r")


@dataclass
class IdentLog:
    """One log as identification reads it: `signals` gap-filled (`fill_gaps`), not aligned."""

    path: str
    signals: dict[str, np.ndarray]
    events: list[dict] = field(default_factory=list)
    metadata: dict = field(default_factory=dict)

    @property
    def procedure(self) -> str:
        return str(self.metadata.get("procedure", ""))


def read_log(path: Path | str, names, optional=()) -> IdentLog:
    """Read the signals `names` (each required) and those of `optional` the log has (docs/reference/signals.md).

    Raises EpsrigError naming the file, the missing signal and the ones the log has."""
    from epsrig.log import LogReader

    if not Path(path).exists():
        raise EpsrigError(f"{path}: no such log file")
    r = LogReader(path)
    have = set(r.signal_names())
    missing = [s for s in names if s not in have]
    if missing:
        raise EpsrigError(f"{path}: signal(s) {', '.join(missing)} missing (log has "
                          f"{', '.join(sorted(have)) or 'no signals'})")
    sig = {k: np.asarray(v, float) for k, v in
           r.signals(list(names) + [s for s in optional if s in have and s not in names]).items()}
    if len(sig["t"]) < MIN_SAMPLES:
        raise EpsrigError(f"{path}: {len(sig['t'])} samples in /signals (an identification needs at least "
                          f"{MIN_SAMPLES})")
    sig = {k: v for k, v in sig.items() if k in names or k == "t" or np.isfinite(v).any()}  # an empty optional: absent
    sig = fill_gaps(sig, path)
    return IdentLog(str(path), sig, list(r.events or []), dict(r.metadata or {}))


def fill_gaps(sig: dict[str, np.ndarray], source="log") -> dict[str, np.ndarray]:
    """Signals are NaN until a stream's first message (and across a dropout): interpolate over them
    (held at the ends). A signal with no finite sample at all is an error naming it."""
    t = sig["t"]
    out = {"t": t}
    for k, v in sig.items():
        if k == "t":
            continue
        ok = np.isfinite(v)
        if ok.all():
            out[k] = v
        elif not ok.any():
            raise EpsrigError(f"{source}: signal '{k}' has no finite sample")
        else:
            out[k] = np.interp(t, t[ok], v[ok])
    return out


def ecu_delay_of(metadata: Mapping, given: float | None = None, where: str = "log") -> float:
    """The ECU filter delay (s) a log is aligned by: `given` (the commands' --ecu-delay) when set,
    else the log's own (metadata `ecu_delay`, which `epsrig import` writes: 0 unless the user
    knows the other DAQ's ECU filter), else ECU_DELAY, the reference ECU of the rig epsrig drives.

    The reference ECU's delay is not imposed on another DAQ's logs: where their signals are in step,
    shifting the load cell by 2 ms makes the torques lead it by 2 ms, a misalignment no effect of
    the library can take back (a delay is >= 0) and which library terms then stand in for. On the
    independent rig's six units (no ECU filter; one with the torques 3 ms late) `diagnose` named the
    late torques and nothing wrong with the log's own 0, and named none where they were late
    against a load cell shifted by 2 ms. `where` (the log's path) names the file in an error."""
    if given is not None:
        return float(given)
    from epsrig.log.importers.to_log import ECU_DELAY_KEY, ECU_DELAY_MAX, ecu_delay_value

    own = metadata.get(ECU_DELAY_KEY)
    if own is None:
        return ECU_DELAY
    d = ecu_delay_value(own)  # the range `epsrig import --ecu-delay` accepts
    if d is None:
        raise EpsrigError(f"{where}: metadata {ECU_DELAY_KEY} = {own!r} is not a delay in 0 ... {ECU_DELAY_MAX:g} s "
                          "(re-import the file with --ecu-delay S, or give --ecu-delay S)")
    return d


def align(signals: Mapping, ecu_delay: float) -> dict:
    """Delay the load-cell-side signals (F_r, x_r) by the ECU filter delay (linear interpolation)."""
    out = dict(signals)
    if not ecu_delay:
        return out
    t = np.asarray(signals["t"], float)
    for k in LOADCELL_SIDE:
        if k in out:
            v = np.asarray(out[k], float)
            out[k] = np.interp(t - ecu_delay, t, v, left=v[0] if len(v) else 0.0)
    return out


def measured_friction(sig: Mapping, mech: Mechanics) -> np.ndarray:
    """Eq. (1d) solved for T_f with the measured F_r (Nm, motor side):

        T_f,meas = T_1m - F_r / i_APA - J_1m * domega_rot/dt,   T_1m = k T_em + (i_pi/i_APA) T_sen (eq. 1a)

    with k = `mech.T_em_gain` (the motor torque per reported T_em; 1 unless `fit friction` found a
    torque-gain error),

    `sig`: t, T_sen, T_em, omega_rot, F_r on one time base (see `align`). The derivative is the
    zero-phase one of `estimator.effects.derive(causal=False)` (Savitzky-Golay), so that the filter
    lag does not bias the balance."""
    t = np.asarray(sig["t"], float)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1e-3
    if not dt > 0:
        raise EpsrigError("signal time base 't' is not increasing")
    T_1m = mech.T_em_gain * np.asarray(sig["T_em"], float) + (mech.i_pi / mech.i_APA) * np.asarray(sig["T_sen"], float)
    domega = zero_phase_deriv(np.nan_to_num(np.asarray(sig["omega_rot"], float)), dt)
    return T_1m - np.asarray(sig["F_r"], float) / mech.i_APA - mech.J_1m * domega
