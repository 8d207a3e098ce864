"""The vector layouts of the estimator's compiled kernel (`estimator/core.py`): its config vector,
its state vector and its outputs, each one ordered tuple of names.

The indices are derived from the tuples (an `IntEnum` per layout: ``State.phi``, ``Cfg.i_APA``,
``Out.F_r_hat``), so a name is written once and the kernel reads ``st[State.phi]``; numba takes
the members as compile-time constants. A block longer than one entry (the observer's matrices, the
sync ring) is one name with its length; the members are the first index of each block.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from estimator.friction import FP_LEN


def layout(name: str, blocks: tuple[tuple[str, int], ...]) -> tuple[type[IntEnum], int]:
    """An IntEnum `name` of the first index of each block of a vector (the `blocks`, (name, length)
    pairs, laid end to end in their order) and the vector's length."""
    starts, at = [], 0
    for block, n in blocks:
        starts.append((block, at))
        at += n
    return IntEnum(name, starts), at


def pack(blocks: tuple[tuple[str, int], ...], values: dict) -> np.ndarray:
    """The vector of layout `blocks` with each block's `values` by name; a block of length 0 (the
    last) takes what it is given."""
    names = {block for block, _n in blocks}
    if set(values) != names:
        raise ValueError(f"layout: the values of {sorted(set(values) ^ names)} do not match its blocks")
    parts = []
    for block, n in blocks:
        v = np.atleast_1d(np.asarray(values[block], dtype=float)).ravel()
        if n and v.size != n:
            raise ValueError(f"layout block {block}: {v.size} values for {n} entries")
        parts.append(v)
    return np.ascontiguousarray(np.concatenate(parts))


#: the config vector: settings, mechanics, the observer's matrices, the friction vector, the map
CFG_LAYOUT = (
    ("dt", 1), ("mode", 1), ("fc", 1),  # s; MODE_RACK_FORCE or MODE_FRICTION; 1 = friction compensation on
    ("dead_zone", 1), ("SP_A", 1), ("SP_B", 1),  # rad/s; the eq. (4) standstill window (rad/s, rad/s2)
    ("a_acc", 1), ("a_out", 1),  # coefficients of the acceleration's and the output's low-pass
    ("i_APA", 1), ("i_pi", 1), ("J_1m", 1), ("T_em_gain", 1),  # mechanics (eq. 1a, 1d)
    ("delay_torque", 1), ("delay_speed", 1),  # sync delays (samples) of T_sen, T_em and of omega_rot, phi_rot
    # error-injection adaptation (Fig. 13): on, tau (s), its speed window (rad/s), |T_sen|, |x_r| limits, k0 bounds
    ("adapt", 1), ("tau", 1), ("omega_min", 1), ("omega_max", 1), ("T_sen_max", 1), ("x_r_max", 1),
    ("k0_min", 1), ("k0_max", 1),
    ("output_lead", 1),  # s, order-2 disturbance model only
    ("friction_speed", 1),  # speed of the friction path: 0 measured omega_rot, 1 observer omega, 2 angle rate
    ("creep_play", 1),  # half width of the creep play on the angle inside the dead zone (rad, 0 = off)
    ("standstill_dwell", 1),  # samples the eq. (4) window must hold before the limiter acts
    ("standstill_freeze", 1),  # 1: bristles frozen (no creep play) while the debounced standstill holds
    ("A_d", 16), ("B_d", 4), ("K", 8),  # the observer (eq. 11): row-major A_d (4 x 4), B_d, K (4 x 2)
    ("fp", FP_LEN),  # the friction vector (estimator.friction)
    # the 2Q/4Q map, of variable length: n_om, n_F, om grid, F grid, T_pos, T_neg (n_om x n_F each)
    ("map", 0),
)
Cfg, CFG_LEN = layout("Cfg", CFG_LAYOUT)  # CFG_LEN: the length without the map

NRING = 256  # samples of the sync ring buffer (a power of two: index masks)
N_LAST = 6  # the inputs whose last valid value is held: T_sen, T_em, omega_rot, phi_rot, F_meas, T_extra
#: the state vector
STATE_LAYOUT = (
    ("phi", 1), ("omega", 1), ("d", 1), ("dd", 1),  # the observer's x: angle, speed, disturbance, its rate
    ("z", 1),  # LuGre bristle state (eq. 2a)
    ("u", 1),  # the observer input of the previous sample (eq. 5b)
    ("omega_prev", 1), ("acc", 1),  # the friction path's speed of the previous sample, its filtered rate
    ("fout", 1), ("ffb", 1),  # the output low-pass; the rack force fed back into the load of eq. (3)
    ("init", 1), ("k", 1),  # 1 once the first complete sample was seen; samples since then
    ("k0_pos", 1), ("k0_neg", 1),  # in use (adapted, Fig. 13)
    ("phi_prev", 1), ("play", 1),  # the observer angle of the previous sample; the creep play's position
    ("still", 1),  # samples the eq. (4) standstill window has held without a break (debounce counter)
    ("moved", 1),  # 1 once the friction-path speed has left the standstill window (|w| >= SP_A)
    ("last", N_LAST),  # the last valid value of each input
    ("head", 1), ("ring", 4 * NRING),  # the sync ring: its head, then T_sen, T_em, omega_rot, phi_rot
)
State, ST_LEN = layout("State", STATE_LAYOUT)

#: the outputs of one sample (`Estimator.last`, the columns of `estimate_log_arrays`)
OUT_NAMES = ("F_r_hat", "T_f_hat", "F_r_raw", "T_f_obs", "T_f_model", "z", "T_1m", "u", "omega_hat",
             "phi_hat", "domega_rot", "limiter", "k0_pos", "k0_neg", "adapt", "omega_sync", "phi_sync",
             "T_sen_sync", "F_r_rate")
Out = IntEnum("Out", OUT_NAMES, start=0)
N_OUT = len(OUT_NAMES)
