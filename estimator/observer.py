"""Linear disturbance observer (LDO) design: extended 1-mass model (paper eq. 6-9), exact
discretisation, observability check (eq. 9) and the steady-state Kalman gain (the paper's LQE).

Continuous extended model, state x = [phi_rot, omega_rot, x_d, xdot_d], input u_s, y = [phi_rot, omega_rot]:

    A = [[0, 1, 0, 0], [0, 0, e, 0], [0, 0, 0, a], [0, 0, 0, 0]],  B = [0, 1/J_1m, 0, 0]^T,
    C = [[1, 0, 0, 0], [0, 1, 0, 0]]

with e = -1/(i_APA J_1m) and x_d = F_r for rack-force estimation (eq. 7b, 7c), or e = -1/J_1m and
x_d = T_f for the friction re-configuration of Fig. 9 (F_r measured, moved into the input).
Disturbance model (eq. 8): order 1 is the paper's constant disturbance, A_d = 0 (a = 0, the fourth
state is unused and held at zero); order 2 adds the disturbance rate, A_d = [[0, 1], [0, 0]] (a = 1),
which tracks ramps without steady-state lag and allows a delay-compensating lead on the output.

Noise model (all from sensor physics, see docs/explanation/estimator.md):
  * measurement: R = diag(sigma_phi^2, sigma_omega^2) (per-sample variances of phi_rot, omega_rot);
  * input torque: u_s carries white per-sample noise of variance sigma_T^2 -> Q_u = B_d B_d^T sigma_T^2;
  * disturbance: order 1: x_d is a random walk with spectral density q_F (N^2/s); order 2: its rate is
    a random walk with spectral density q_dF (N^2/s^3) plus q_F on x_d (friction mode: both / i_APA^2);
    discretised with Van Loan's method (exact for the continuous model, with expm).
Gain: P = solve_discrete_are(A_d^T, C^T, Q_d, R) (prior covariance), K = P C^T (C P C^T + R)^-1.
The observer (eq. 11 in discrete "current estimator" form) is
    x^-_k = A_d x_{k-1} + B_d u_{k-1},   x_k = x^-_k + K (y_k - C x^-_k).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from epsrig.errors import EpsrigError

MODE_RACK_FORCE = 0
MODE_FRICTION = 1
C_MEAS = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
NX = 4


@dataclass
class ObserverDesign:
    A: np.ndarray      # continuous extended system matrix (eq. 9a)
    B: np.ndarray      # continuous input vector
    Ad: np.ndarray     # exact zero-order-hold discretisation
    Bd: np.ndarray
    C: np.ndarray
    Qd: np.ndarray     # discrete process noise covariance
    R: np.ndarray      # measurement noise covariance
    P: np.ndarray      # steady-state prior (predicted) covariance
    Pf: np.ndarray     # steady-state posterior (filtered) covariance
    K: np.ndarray      # steady-state Kalman gain (4 x 2; row 3 zero for order 1)
    obs_rank: int      # rank of the Kalman observability matrix of (A, C) (eq. 9)
    poles: np.ndarray  # discrete poles of the error dynamics (I - K C) A_d (of the used states)
    order: int = 1

    @property
    def bandwidth_hz(self) -> float:
        """Slowest error-dynamics pole as a continuous frequency (Hz) - how fast x_d is tracked."""
        fs_dt = -np.log(np.abs(self.poles))
        return float(np.min(fs_dt) / (2 * np.pi * self._dt))

    _dt: float = 1e-3


def extended_model(J_1m: float, i_APA: float, mode: int = MODE_RACK_FORCE, order: int = 1):
    """Continuous (A, B, C) of eq. (9) with n = 2 + order states; mode 0: x_d = F_r, mode 1: x_d = T_f."""
    e = -1.0 / (i_APA * J_1m) if mode == MODE_RACK_FORCE else -1.0 / J_1m
    n = 2 + order
    A = np.zeros((n, n))
    A[0, 1] = 1.0
    A[1, 2] = e
    if order == 2:
        A[2, 3] = 1.0
    B = np.zeros((n, 1))
    B[1, 0] = 1.0 / J_1m
    return A, B, C_MEAS[:, :n].copy()


def observability_rank(A: np.ndarray, C: np.ndarray) -> int:
    """Rank of the Kalman observability matrix [C; CA; ...; CA^(n-1)] (paper: full rank for eq. 9)."""
    n = A.shape[0]
    blocks = [C]
    for _ in range(n - 1):
        blocks.append(blocks[-1] @ A)
    return int(np.linalg.matrix_rank(np.vstack(blocks)))


def discretise(A: np.ndarray, B: np.ndarray, Qc: np.ndarray, dt: float):
    """Exact ZOH discretisation (expm of the augmented matrix) and Van Loan's process-noise integral."""
    n = A.shape[0]
    M = np.zeros((n + B.shape[1], n + B.shape[1]))
    M[:n, :n] = A
    M[:n, n:] = B
    E = sla.expm(M * dt)
    Ad, Bd = E[:n, :n], E[:n, n:]
    V = np.zeros((2 * n, 2 * n))
    V[:n, :n] = -A
    V[:n, n:] = Qc
    V[n:, n:] = A.T
    G = sla.expm(V * dt)
    Qd = Ad @ G[:n, n:]
    return Ad, Bd, 0.5 * (Qd + Qd.T)


def design_observer(J_1m: float, i_APA: float, fs: float, sigma_phi: float, sigma_omega: float,
                    sigma_T: float, q_F: float, mode: int = MODE_RACK_FORCE, order: int = 1,
                    q_dF: float = 0.0) -> ObserverDesign:
    """Discretise eq. (9) at fs, check observability (eq. 9 rank), solve the DARE for the steady-state
    gain. Matrices are returned padded to NX = 4 states (unused rows/columns zero) for the kernel."""
    if order not in (1, 2):
        raise EpsrigError(f"estimator.disturbance_order = {order}: must be 1 or 2")
    dt = 1.0 / fs
    A, B, C = extended_model(J_1m, i_APA, mode, order)
    n = A.shape[0]
    rank = observability_rank(A, C)
    if rank < n:
        raise EpsrigError(f"estimator: extended model not observable (rank {rank} < {n})")
    scale = 1.0 if mode == MODE_RACK_FORCE else 1.0 / i_APA**2
    Qc = np.zeros((n, n))
    Qc[2, 2] = q_F * scale
    if order == 2:
        if q_dF <= 0:
            raise EpsrigError("estimator.q_dF must be > 0 with disturbance_order = 2")
        Qc[3, 3] = q_dF * scale
    Ad, Bd, Qd = discretise(A, B, Qc, dt)
    if observability_rank(Ad, C) < n:
        raise EpsrigError("estimator: discretised model not observable at this sample rate")
    Qd = Qd + (Bd @ Bd.T) * sigma_T**2
    R = np.diag([sigma_phi**2, sigma_omega**2])
    try:
        P = sla.solve_discrete_are(Ad.T, C.T, Qd, R)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise EpsrigError(f"estimator: Riccati equation has no solution for these noise settings ({e})") from None
    S = C @ P @ C.T + R
    K = P @ C.T @ np.linalg.inv(S)
    Pf = (np.eye(n) - K @ C) @ P
    poles = np.linalg.eigvals((np.eye(n) - K @ C) @ Ad)

    def pad(M, shape):
        out = np.zeros(shape)
        out[: M.shape[0], : M.shape[1]] = M
        return out

    # the unused 4th state of order 1 gets unit prior variance so that P stays invertible (RTS gain)
    Pp = pad(P, (NX, NX))
    Pfp = pad(0.5 * (Pf + Pf.T), (NX, NX))
    if n < NX:
        Pp[3, 3] = Pfp[3, 3] = 1.0
    d = ObserverDesign(pad(A, (NX, NX)), pad(B, (NX, 1)), pad(Ad, (NX, NX)), pad(Bd, (NX, 1))[:, 0],
                       C_MEAS.copy(), pad(Qd, (NX, NX)), R, Pp, Pfp, pad(K, (NX, 2)), rank, poles, order)
    d._dt = dt
    return d


def rts_gain(design: ObserverDesign) -> np.ndarray:
    """Steady-state Rauch-Tung-Striebel smoother gain G = P_f A_d^T P^-1 (same extended model)."""
    n = 2 + design.order
    G = np.zeros((NX, NX))
    G[:n, :n] = design.Pf[:n, :n] @ design.Ad[:n, :n].T @ np.linalg.inv(design.P[:n, :n])
    return G
