"""The logs as the effect fit reads them (`LogData`): the friction measured through the torque
balance (paper eq. 1d, `identification.measured`), averaged over blocks of BLOCK samples, the
samples in gross sliding, and the zero-check rows of a preload-id run (see
`identification.effect_fit` for the model fitted to them)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from estimator.effects import derive, effect_signals, estimate_with_effects

from .measured import ECU_DELAY, align, ecu_delay_of, measured_friction, read_log

BLOCK = 8              # samples per averaging block (8 ms at 1 kHz)
LOWPASS = 15.0         # Hz   zero-phase low-pass (2nd-order Butterworth, forward-backward) before
                       #      the blocks: the 1-mass model of eq. (1) holds below ~10 Hz (paper Fig. 5)
EDGE = 0.04            # s    sliding stretches are shortened by this at both ends (filter support)
TRAVEL_MIN = 0.25     # rad   rotor travel since the last reversal before a sample counts as sliding
TRAVEL_ZSS = 5.0      # 1     ... and at least this many presliding angles T_fs/sigma0 (eq. 2a)
NEEDED = ("T_sen", "T_em", "omega_rot", "F_r")
OPTIONAL = ("phi_rot", "x_r", "temp", "delta_sw", "omega_sw")
REST_LEAD = 0.2        # s      zero-check samples count from this long after the `zero` step starts
REST_OMEGA = 0.5       # rad/s  ... while the low-passed |omega_rot| stays below this (rotor at rest)
REST_OMEGA_SW = 0.05   # rad/s  ... and the low-passed |omega_sw| below this (wheel at rest)


def base_columns(sig: dict) -> dict[str, np.ndarray]:
    """Regressors of eq. (3): T_f = u+ (k0+ + kw+|w| + kr+|F|) + u- (k0- + kw-|w| + kr-|F|)."""
    up, un, aw, aF = sig["u_pos"], sig["u_neg"], sig["abs_omega"], sig["abs_F"]
    return {"k0_pos": up, "kw_pos": up * aw, "kr_pos": up * aF,
            "k0_neg": un, "kw_neg": un * aw, "kr_neg": un * aF}


def travel_since_reversal(omega: np.ndarray, dt: float) -> np.ndarray:
    """Rotor angle (rad) turned since the last sign change of omega_rot."""
    s = np.sign(omega)
    inc = np.abs(omega) * dt
    cs = np.cumsum(inc)
    change = np.ones(len(omega), bool)
    change[1:] = s[1:] != s[:-1]
    start = np.maximum.accumulate(np.where(change, np.arange(len(omega)), 0))
    return cs - cs[start] + inc[start]


@dataclass
class LogData:
    """One log prepared for fitting: derived signals at full rate and the sliding blocks."""

    name: str
    procedure: str
    sig: dict
    y_full: np.ndarray            # T_f,meas (Nm) at full rate
    valid_full: np.ndarray        # samples usable for any comparison
    sliding_full: np.ndarray      # samples in gross sliding
    blocks: np.ndarray            # (nb, BLOCK) sample indices of the sliding blocks
    y: np.ndarray                 # block means of y_full
    t_blk: np.ndarray
    #: zero-check blocks (rest, wheel free, see the module docstring) and their reading r*T_sen (Nm)
    rest_blocks: np.ndarray = field(default_factory=lambda: np.zeros((0, BLOCK), int))
    y_rest: np.ndarray = field(default_factory=lambda: np.zeros(0))
    t_rest: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: the log's signals as read (estimator.effects.effect_signals, not aligned): what the rack-force
    #: estimator sees, online and offline, and the load cell's F_r it is compared with
    raw: dict = field(default_factory=dict)

    def agg(self, x: np.ndarray, smooth: bool = True) -> np.ndarray:
        """Block means of a full-rate series (low-passed first: a linear operation, so it commutes
        with the linear-in-parameters model)."""
        x = np.asarray(x, float)
        if x.ndim == 0 or x.shape[0] != self.y_full.shape[0]:
            x = np.broadcast_to(x, self.y_full.shape)
        if smooth and LOWPASS and len(x) > 30:
            x = _lowpass(np.nan_to_num(x), self.sig["dt"])
        return x[self.blocks].mean(axis=1)

    def rack_force_error(self, params, stop: int | None = None) -> np.ndarray:
        """F_r - F_r_hat (N) of the offline estimator with `params` on the signals as read (what the
        online estimator sees; `estimator.effects.RecordedLog`); `stop`: on the first `stop`
        samples only (the estimator is causal, so the estimate there is the whole log's, except
        that the offline passes stop by their convergence on these samples)."""
        raw = self.raw
        if stop is not None:
            n = len(raw["t"])
            raw = {k: (v[:stop] if isinstance(v, np.ndarray) and v.shape[:1] == (n,) else v) for k, v in raw.items()}
        try:
            F_hat = np.asarray(estimate_with_effects(params, raw)["F_r_hat"], float)
        except EpsrigError as e:  # the estimator names the signal, the user needs the file too
            raise EpsrigError(f"{self.name}: {e}") from None
        return np.asarray(raw["F_r"], float) - F_hat

    def agg_rest(self, x: np.ndarray) -> np.ndarray:
        """Block means of a full-rate series over the zero-check blocks (no filter: a short window)."""
        x = np.asarray(x, float)
        if x.ndim == 0 or x.shape[0] != self.y_full.shape[0]:
            x = np.broadcast_to(x, self.y_full.shape)
        return x[self.rest_blocks].mean(axis=1) if len(self.rest_blocks) else np.zeros(0)


def zero_windows(events) -> list[tuple[float, float]]:
    """(t_start, t_end) of the `zero` steps (a step lasts until the next step event, docs/reference/log-format.md)."""
    steps = sorted((float(e["t"]), (e.get("params") or {}).get("phase")) for e in (events or [])
                   if e.get("kind") == "step")
    out = []
    for i, (t0, ph) in enumerate(steps):
        if ph == "zero":
            out.append((t0, steps[i + 1][0] if i + 1 < len(steps) else math.inf))
    return out


def _rest_blocks(signals: dict, sig: dict, valid: np.ndarray, events) -> np.ndarray:
    wins = zero_windows(events)
    t = sig["t"]
    n = len(t)
    if not wins or n < BLOCK:
        return np.zeros((0, BLOCK), int)
    m = np.zeros(n, bool)
    for t0, t1 in wins:
        m |= (t >= t0 + REST_LEAD) & (t < t1)
    m &= valid & np.isfinite(np.asarray(signals["T_sen"], float))
    m &= np.abs(_lowpass(np.nan_to_num(sig["omega_rot"]), sig["dt"])) < REST_OMEGA
    if "omega_sw" in signals:
        wsw = np.asarray(signals["omega_sw"], float)
        m &= np.isfinite(wsw) & (np.abs(_lowpass(np.nan_to_num(wsw), sig["dt"])) < REST_OMEGA_SW)
    nb = n // BLOCK
    idx = np.arange(nb * BLOCK).reshape(nb, BLOCK)
    return idx[m[idx].all(axis=1)]


def _lowpass(x: np.ndarray, dt: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt

    wn = LOWPASS * 2.0 * dt
    if not 0 < wn < 1:
        return x
    sos = butter(2, wn, output="sos")
    return sosfiltfilt(sos, x)


def _erode(mask: np.ndarray, k: int) -> np.ndarray:
    """Drop k samples at both ends of every True stretch."""
    if k <= 0 or not mask.any():
        return mask
    from scipy.ndimage import binary_erosion

    return binary_erosion(mask, structure=np.ones(2 * k + 1, bool), border_value=0)


def prepare(signals: dict, params, name: str = "", procedure: str = "", ecu_delay: float | None = None,
            events=None) -> LogData:
    """Derive the signals of one log and find its gross-sliding blocks and, with the log's `events`,
    its zero-check blocks (see module docstring). `ecu_delay` (s): the ECU filter delay F_r and x_r
    are shifted by (`align`); None means the reference ECU_DELAY (signals without a log's metadata)."""
    for k in NEEDED:
        if k not in signals:
            raise EpsrigError(f"{name or 'log'}: signal {k} missing (compare/diagnose need {', '.join(NEEDED)})")
    raw = effect_signals(signals["t"], signals)
    signals = align(signals, ECU_DELAY if ecu_delay is None else float(ecu_delay))
    mech = params.mechanics
    sig = derive(signals, mech, causal=False, params=params)
    n = len(sig["t"])
    y = measured_friction(signals, mech)
    valid = np.isfinite(y)
    for k in NEEDED:
        valid &= np.isfinite(np.asarray(signals[k], float))
    if "x_r" in signals:
        xr = np.asarray(signals["x_r"], float)
        valid &= ~(np.abs(xr) > 0.95 * mech.x_r_max)
    trav = travel_since_reversal(np.nan_to_num(sig["omega_rot"]), sig["dt"])
    zss = sig["T_fs_ref"] / params.lugre.sigma0
    sliding = valid & (trav > np.maximum(TRAVEL_MIN, TRAVEL_ZSS * zss)) & (sig["abs_omega"] > 0.05)
    use = _erode(sliding, int(round(EDGE / sig["dt"])))
    nb = n // BLOCK
    idx = np.arange(nb * BLOCK).reshape(nb, BLOCK)
    ok = use[idx].all(axis=1) if nb else np.zeros(0, bool)
    blocks = idx[ok]
    lg = LogData(name, procedure, sig, y, valid, sliding, blocks, np.zeros(0),
                 sig["t"][blocks].mean(axis=1) if len(blocks) else np.zeros(0), raw=raw)
    lg.y = lg.agg(y) if len(blocks) else np.zeros(0)
    lg.rest_blocks = _rest_blocks(signals, sig, valid, events)
    if len(lg.rest_blocks):
        lg.y_rest = lg.agg_rest(sig["r"] * np.nan_to_num(sig["T_sen"]))
        lg.t_rest = sig["t"][lg.rest_blocks].mean(axis=1)
    return lg


def prepare_log(path: str | Path, params, ecu_delay: float | None = None) -> LogData:
    """Read one log (`measured.read_log`) and `prepare` it; `ecu_delay` (s; None: the log's own,
    `measured.ecu_delay_of`)."""
    lg = read_log(path, NEEDED, OPTIONAL)
    return prepare(lg.signals, params, name=str(path), procedure=lg.procedure,
                   ecu_delay=ecu_delay_of(lg.metadata, ecu_delay, str(path)),
                   events=lg.events)


# ---------------------------------------------------------------------------------------------------
