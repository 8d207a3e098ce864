"""Order analysis of the residual over the rotor angle: is what the model leaves periodic in
phi_rot, and at which order (periods per rotor revolution)?

The pointer's binned signals cannot show a ripple: a ripple's value depends on the phase
n phi_rot, not on the level of phi_rot. A cogging torque (integer order), the balls of a ball screw
passing a point (a non-integer order of the nut, mapped through the belt), a belt's teeth: each
makes the residual periodic in the rotor angle at an order the model may not know, and the
library's `rotor_angle_ripple` searches integer orders only.

Method (order tracking in the angle domain, as for rotating machinery). The rows' residual z (the
pointer's, speed-corrected) is summed in bins of phi_rot of width 2 pi / BINS_PER_REV, one series
per speed sign (an additive ripple changes sign in z = e / u with the speed), and each series is
Fourier-transformed over the angle: |sum_i z_i exp(-j n phi_i)|^2 for the orders n of the
transform's grid, 2 pi / (the angle range the rows span) apart, zero-padded PAD times (a peak
between grid points loses at most ~10 % of its power). The order with the most power, summed over
the two speed signs, between ORDER_MIN and ORDER_MAX is the candidate. Its statistic is the share
of z that a sine and a cosine of that order (per speed sign) explain held out, fitted on the
training folds of each test fold, which ranks beside the pointer's other signals. The null is the
same procedure (the search over the orders included) on each circularly shifted residual, so the
best order of noise is what "nothing periodic" looks like on this log.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

ORDER_MIN = 0.5       # periods per rotor revolution: below, a slow drift over the stroke, not a ripple
ORDER_MAX = 60.0      # the library's ripple search range
BINS_PER_REV = 128    # angle bins per revolution: the transform reaches order 64 > ORDER_MAX
PAD = 4               # zero padding of the angle series
#: angle bins held at once (bins x shifts) by `best_orders`, to bound its memory
CHUNK = 1_000_000


def _bins(phi: np.ndarray) -> tuple[np.ndarray, int]:
    w = 2 * np.pi / BINS_PER_REV
    b = np.floor((phi - phi.min()) / w).astype(int)
    return b, int(b.max()) + 1


def _orders(nb: int) -> tuple[np.ndarray, int]:
    """The orders of the padded transform of nb bins and its length."""
    L = int(2 ** np.ceil(np.log2(max(nb * PAD, 16))))
    return np.fft.rfftfreq(L, d=2 * np.pi / BINS_PER_REV) * 2 * np.pi, L


def best_orders(z: np.ndarray, phi: np.ndarray, sgn: np.ndarray) -> np.ndarray:
    """The order with the most power in [ORDER_MIN, ORDER_MAX] for each column of `z` (rows x
    series; one column: the residual itself), the power of the two speed signs summed."""
    z = z.reshape(len(z), -1)
    b, nb = _bins(phi)
    n_ord, L = _orders(nb)
    band = (n_ord >= ORDER_MIN) & (n_ord <= ORDER_MAX)
    if not band.any():
        return np.full(z.shape[1], np.nan)
    out = np.empty(z.shape[1])
    step = max(1, CHUNK // max(nb, 1))
    for k in range(0, z.shape[1], step):
        Z = z[:, k:k + step]
        power = np.zeros((int(band.sum()), Z.shape[1]))
        for s in (-1.0, 1.0):
            m = sgn == s
            if not m.any():
                continue
            A = sparse.csr_matrix((np.ones(int(m.sum())), (b[m], np.arange(int(m.sum())))), shape=(nb, int(m.sum())))
            F = np.fft.rfft(np.asarray(A @ Z[m]), n=L, axis=0)[band]
            power += F.real ** 2 + F.imag ** 2
        out[k:k + step] = n_ord[band][np.argmax(power, axis=0)]
    return out


def _columns(phi: np.ndarray, sgn: np.ndarray, order: float) -> np.ndarray:
    c, s = np.cos(order * phi), np.sin(order * phi)
    pos = (sgn > 0).astype(float)
    neg = 1.0 - pos
    return np.column_stack([c * pos, s * pos, c * neg, s * neg])


def held_out_share(z: np.ndarray, phi: np.ndarray, sgn: np.ndarray, folds: np.ndarray, order: float) -> float:
    """Share of z that sin/cos(order phi) per speed sign explain, held out (`held_out_fit`)."""
    if not np.isfinite(order):
        return 0.0
    return explained_share(z, held_out_fit(z, phi, sgn, folds, order))


def explained_share(z: np.ndarray, pred: np.ndarray) -> float:
    """1 - |z - pred|^2 / |z|^2: the share of z a prediction explains (0 for z = 0); the pointer's
    statistic for every signal."""
    tot = float(z @ z)
    r = z - pred
    return 1.0 - float(r @ r) / tot if tot > 0 else 0.0


def held_out_fit(z: np.ndarray, phi: np.ndarray, sgn: np.ndarray, folds: np.ndarray, order: float) -> np.ndarray:
    """sin/cos(order phi) per speed sign fitted to z, each fold predicted by the least squares of
    the other folds' rows."""
    X = _columns(phi, sgn, order)
    nf = int(folds.max()) + 1
    k = X.shape[1]
    # per-fold cross-products by bincount (one pass per column pair), the training sums as totals minus the fold's
    Gf = np.empty((nf, k, k))
    for i in range(k):
        for j in range(i, k):
            Gf[:, i, j] = Gf[:, j, i] = np.bincount(folds, X[:, i] * X[:, j], minlength=nf)
    hf = np.stack([np.bincount(folds, X[:, i] * z, minlength=nf) for i in range(k)], axis=1)
    A, h = Gf.sum(axis=0) - Gf, hf.sum(axis=0) - hf
    ridge = 1e-12 * np.trace(A, axis1=1, axis2=2)[:, None, None] * np.eye(k)
    beta = np.linalg.solve(A + ridge + 1e-300 * np.eye(k), h[..., None])[..., 0]
    return np.einsum("ni,ni->n", X, beta[folds])


def order_row(z: np.ndarray, phi: np.ndarray, sgn: np.ndarray, folds: np.ndarray,
              chunks: list[np.ndarray]) -> dict | None:
    """The pointer's row for the rotor angle's orders: `explained` (held-out share at the best
    order), `order`, `pred` (the held-out fit at it), `order_resolution` (the transform's spacing of
    orders, one period over the angle range), and `null` (the same for each shifted residual of `chunks`, rows x shifts)."""
    if len(z) < 8 or np.ptp(phi) < 2 * np.pi / ORDER_MIN:
        return None  # less than one period of the slowest order: nothing to tell
    n0 = float(best_orders(z, phi, sgn)[0])
    null = []
    for Z in chunks:
        for j, n in enumerate(best_orders(Z, phi, sgn)):
            null.append(held_out_share(Z[:, j], phi, sgn, folds, float(n)))
    pred = held_out_fit(z, phi, sgn, folds, n0) if np.isfinite(n0) else np.zeros_like(z)
    return {"signal": "phi_rot", "explained": explained_share(z, pred), "sign": "+", "order": n0, "pred": pred,
            "order_resolution": 2 * np.pi / float(np.ptp(phi)), "null": np.asarray(null)}
