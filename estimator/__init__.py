"""Rack-force estimation for EPS (paper Fig. 8): pure numerics, no I/O.

    from estimator import Estimator, estimate_log_arrays
    est = Estimator(params, fs=1000.0, fc=True)
    F_r_hat, T_f_hat = est.step(T_sen, T_em, omega_rot, phi_rot, T_extra=0.0)
    out = estimate_log_arrays(params, signals, fc=True)   # dict of arrays, identical to stepping
"""

from estimator.core import OUT_NAMES, Estimator
from estimator.offline import estimate_log_arrays, rts_smooth

__all__ = ["Estimator", "estimate_log_arrays", "rts_smooth", "OUT_NAMES"]
