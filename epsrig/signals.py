"""The signal contract (docs/reference/signals.md): names, SI units and meaning.

Every module that produces or consumes a logged signal uses these names. Units are SI, motor side
unless the name says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from operator import attrgetter


@dataclass(frozen=True)
class Signal:
    name: str
    unit: str
    meaning: str


SIGNALS: dict[str, Signal] = {
    s.name: s
    for s in (
        Signal("t", "s", "time since start of the run"),
        Signal("T_sen", "Nm", "torsion-bar (column torque sensor) torque"),
        Signal("T_em", "Nm", "EPS motor torque (as reported by the ECU)"),
        Signal("omega_rot", "rad/s", "EPS motor (rotor) speed"),
        Signal("phi_rot", "rad", "EPS motor (rotor) angle, unwrapped"),
        Signal("F_r", "N", "rack force measured by the load cell (sum of tie-rod forces)"),
        Signal("x_r", "m", "rack position (0 = centre), measured at the tie-rod end by the linear-motor "
                           "encoder: the rack itself is at phi_rot / i_APA, the two differ by the tie-rod "
                           "compliance and lash"),
        Signal("delta_sw", "rad", "steering-wheel angle"),
        Signal("omega_sw", "rad/s", "steering-wheel speed"),
        Signal("temp", "degC", "EPS temperature, where available"),
        Signal("F_r_hat", "N", "estimated rack force"),
        Signal("T_f_hat", "Nm", "estimated friction torque (motor side)"),
    )
}

CONTRACT_NAMES: tuple[str, ...] = tuple(SIGNALS)

#: the columns of a run log's /signals channel, in order: the decoded rig signals of a tick's
#: `rig.command.Reading` (its fields of these names), one row per tick
SIGNAL_COLUMNS: tuple[str, ...] = ("T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "delta_sw", "omega_sw",
                                   "temp")
#: the /signals row of a tick: signal_row(reading) -> the SIGNAL_COLUMNS values in column order
signal_row = attrgetter(*SIGNAL_COLUMNS)


def unit_of(name: str) -> str:
    """Unit of a contract signal, or '' for an extra (non-contract) signal."""
    s = SIGNALS.get(name)
    return s.unit if s else ""


def T_1m(T_em, T_sen, i_pi: float, i_APA: float):
    """Joint 1-mass input torque, paper eq. (1a): T_1m = T_em + (i_pi / i_APA) * T_sen."""
    return T_em + (i_pi / i_APA) * T_sen
