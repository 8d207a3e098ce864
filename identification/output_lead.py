"""The estimator's output lead (`estimator.output_lead`) identified from a rig's own logs.

The ECU filters its signals (T_sen, T_em, omega_rot, phi_rot) before they reach the estimator; the
load cell's F_r does not pass that filter. The estimate F_r_hat therefore lags the load cell by about
the filter's group delay, a property of the ECU, not of the paper's model (paper eq. 6-11 have no
delay). The estimator cancels it to first order, F_r_hat = x_d + lead * xdot_d (order 2: xdot_d is
the observer's rack-force rate, output F_r_rate). The lead that minimises the RMS error against the
load cell over a record with lead 0 is the least-squares slope

    lead = sum (F_r - F_r_hat,0) F_r_rate / sum F_r_rate^2

(a sine sweep excites the band the estimator is used in). This is the RMS-optimal value of exactly
the quantity `estimate` reports; the lag at the peak of the cross-correlation of F_r and F_r_hat
estimates the same delay, but on a 0-4 Hz sweep that peak is so flat that an 8 s record leaves a
95 % interval of several ms, against a few tenths of a ms here.
The slope also takes up model errors that correlate with the force rate (an unmodelled friction
term that follows the load shifts it by milliseconds): it is identified with the model the estimator
will run, so `fit lugre` runs on the params `fit friction` (and its effects) wrote, and is run
again after an effect is added.
The 95 % interval comes from a moving-block bootstrap: the record is cut into blocks of BLOCK_S
seconds (longer than the correlation time of the estimation error), each block contributes its
partial sums, blocks are resampled with replacement and the slope is formed again; the interval is
the 2.5 / 97.5 % quantiles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from epsrig.errors import EpsrigError

LEAD_MAX = 0.05        # s   the schema's bound of output_lead
BLOCK_S = 0.5          # s   bootstrap block length
N_BOOT = 400           #     bootstrap resamples
SEED = 0               #     resampling seed (the interval is reproducible)


@dataclass
class LeadFit:
    lead: float                    # s   as written to the params (clipped to [0, LEAD_MAX])
    ci95: list[float]              # s   moving-block bootstrap interval of the raw slope
    raw: float                     # s   the least-squares slope before clipping
    n: int                         #     samples used
    n_blocks: int
    notes: list[str] = field(default_factory=list)


def fit_output_lead(records: list[tuple[np.ndarray, np.ndarray, np.ndarray, float]], block_s: float = BLOCK_S,
                    n_boot: int = N_BOOT, seed: int = SEED) -> LeadFit:
    """The lead from one or more (F_r, F_r_hat with lead 0, F_r_rate, dt) records (module docstring)."""
    num, den, n_used = [], [], 0
    for F, Fh, rate, dt in records:
        F, Fh, rate = (np.asarray(x, float) for x in (F, Fh, rate))
        ok = np.isfinite(F) & np.isfinite(Fh) & np.isfinite(rate)
        e, g = (F - Fh)[ok], rate[ok]
        m = max(int(round(block_s / dt)), 1)
        nb = len(e) // m
        if nb < 2:
            continue
        E, G = e[:nb * m].reshape(nb, m), g[:nb * m].reshape(nb, m)
        num.append((E * G).sum(axis=1))
        den.append((G * G).sum(axis=1))
        n_used += nb * m
    if not num:
        raise EpsrigError(f"output lead: no record of at least {2 * block_s:g} s with F_r and F_r_hat")
    a, b = np.concatenate(num), np.concatenate(den)
    if not b.sum() > 0:
        raise EpsrigError("output lead: the rack force does not change in these logs (no rate to fit on)")
    raw = float(a.sum() / b.sum())
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), (n_boot, len(a)))
    boots = a[idx].sum(axis=1) / np.maximum(b[idx].sum(axis=1), 1e-300)
    lo, hi = (float(v) for v in np.quantile(boots, [0.025, 0.975]))
    notes = []
    if raw < 0:
        notes.append(f"output lead: F_r_hat leads F_r ({raw * 1e3:.2f} ms); written as 0 (no lag to cancel)")
    if raw > LEAD_MAX:
        notes.append(f"output lead: {raw * 1e3:.1f} ms exceeds {LEAD_MAX * 1e3:g} ms; written as {LEAD_MAX * 1e3:g} ms")
    return LeadFit(lead=min(max(raw, 0.0), LEAD_MAX), ci95=[lo, hi], raw=raw, n=n_used, n_blocks=len(a),
                   notes=notes)


def lead_from_logs(paths: list[str], params) -> LeadFit:
    """`fit_output_lead` over the measure step of each log (the whole log without events), with
    F_r_hat and F_r_rate from the estimator with `params` and lead 0 (the order-2 observer: the
    lead acts on its rate state)."""
    from estimator.effects import estimate_with_effects

    if params.estimator.disturbance_order != 2:
        return LeadFit(0.0, [0.0, 0.0], 0.0, 0, 0, ["output lead: acts on the order-2 observer only "
                                                     "(disturbance_order = 1): left at 0"])
    p0 = params.model_copy(update={"estimator": params.estimator.model_copy(update={"output_lead": 0.0})})
    records = []
    for path in paths:
        sig, m, dt = dynamic_part(path)
        if "F_r" not in sig or "phi_rot" not in sig:
            raise EpsrigError(f"{path}: output lead needs F_r and phi_rot")
        out = estimate_with_effects(p0, sig, fs=1.0 / dt)
        records.append((sig["F_r"][m], np.asarray(out["F_r_hat"], float)[m], np.asarray(out["F_r_rate"], float)[m], dt))
    return fit_output_lead(records)


def dynamic_part(path) -> tuple[dict, np.ndarray, float]:
    """(the estimator's signals of the log, mask of its measure step (the whole log without
    events), sample interval): what the rig-specific estimator settings are identified on."""
    from epsrig.log import LogReader
    from estimator.effects import log_effect_signals

    from .lugre_fit import dynamic_t_range

    r = LogReader(path)
    sig = log_effect_signals(r)
    t = sig["t"]
    rng = dynamic_t_range(r.events) or (t[0], t[-1])
    return sig, (t >= rng[0]) & (t <= rng[1]), float(np.median(np.diff(t)))
