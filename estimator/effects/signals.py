"""The logged signals an effect may use, gathered in one place for every path that evaluates effects:
the offline estimate over a log, the online estimator of a run (one tick at a time), and the
model-vs-measurement comparison. An effect's `uses` names come from EFFECT_INPUTS; each path builds
its signal dict with `effect_signals` (from a log: `log_effect_signals`; from a tick: `tick_signals`),
so no path silently drops one (a missing `temp` would make `derive` fall back to time).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from epsrig.signals import SIGNAL_COLUMNS

#: the decoded rig signals (the /signals channel of a run log, the signal contract of an import)
EFFECT_INPUTS = SIGNAL_COLUMNS


class TickSignals(Protocol):
    """The latest decoded values of one tick (rig.rig.Reading has them all; NaN = not received)."""

    t: float
    T_sen: float
    T_em: float
    omega_rot: float
    phi_rot: float
    F_r: float
    x_r: float
    delta_sw: float
    omega_sw: float
    temp: float


def effect_signals(t: Any, values: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """{"t": t, NAME: values[NAME] for every NAME of EFFECT_INPUTS present} as float64 arrays of one
    length (scalars of one tick become 1-element arrays). Other keys of `values` are ignored."""
    tt = np.atleast_1d(np.asarray(t, dtype=float))
    out = {"t": tt}
    for k in EFFECT_INPUTS:
        v = values.get(k)
        if v is None:
            continue
        a = np.atleast_1d(np.asarray(v, dtype=float))
        if a.shape == tt.shape:
            out[k] = a
    return out


class SignalSource(Protocol):
    """What `log_effect_signals` reads (epsrig.log.LogReader)."""

    def signal_names(self) -> list[str]: ...

    def signals(self, names: list[str]) -> dict: ...


def log_effect_signals(reader: SignalSource) -> dict[str, np.ndarray]:
    """`effect_signals` of every EFFECT_INPUTS signal the log's /signals has."""
    have = set(reader.signal_names())
    names = [k for k in EFFECT_INPUTS if k in have]
    sig = reader.signals(names)
    return effect_signals(sig["t"], sig)


def tick_signals(rd: TickSignals) -> dict[str, float]:
    """The EFFECT_INPUTS values of one tick, by name."""
    return {"T_sen": rd.T_sen, "T_em": rd.T_em, "omega_rot": rd.omega_rot, "phi_rot": rd.phi_rot, "F_r": rd.F_r,
            "x_r": rd.x_r, "delta_sw": rd.delta_sw, "omega_sw": rd.omega_sw, "temp": rd.temp}
