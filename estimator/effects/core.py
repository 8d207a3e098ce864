"""The effect interface: a named physical term added to the 1-mass friction/plant model (issue 7).

Sign convention (the same as `T_f` in paper eq. 1d): an effect contributes a torque `T_extra`
(Nm, motor side) on the same side of the balance as the friction,

    J_1m * domega_rot/dt = T_1m - F_r / i_APA - T_f,1m - T_extra          (eq. 1d + effect)

so the friction measured through the torque balance, `T_f,meas = T_1m - F_r/i_APA - J_1m*domega`,
is modelled as `T_f(eq. 2/3) + T_extra`. An effect may also change model parameters
(`update_params`, e.g. `inertia_error` changes `J_1m`).

An effect is an `Effect` instance with
  * `name`, `summary` (one line), `doc` (the physics in one paragraph), `equation` (text),
  * `params`: a list of `Param` (name, unit, initial value, typical range, bounds, `linear`),
  * `columns(sig, nl)`: for the *linear* params, the regressor column of each (T_extra is
    `sum(p[k] * column[k])`), given the values `nl` of the non-linear params,
  * optionally `term(sig, p)` (the general form; the default sums the columns),
  * optionally `estimator_term(sig, p)` (what the estimator adds; default `term`) and
    `update_params(eps_params, p)`.
`sig` is the dict of derived signals built by `derive()` (see there for the names).
"""

from __future__ import annotations

import contextlib
import math
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError

try:  # numba is a project dependency; the fallback keeps the module importable without it
    from numba import njit
except ImportError:  # pragma: no cover
    def njit(*a, **k):
        return (lambda f: f) if not (a and callable(a[0])) else a[0]


def user_code_error(e: BaseException, path: str | Path, what: str = "") -> EpsrigError:
    """One line for an exception raised by the code of a user effect file: the file, the line of the
    traceback's last frame inside that file (the user's own code, not numpy's), the exception."""
    p = str(Path(path).resolve())
    line = None
    if isinstance(e, SyntaxError) and e.filename and str(Path(e.filename).resolve()) == p:
        line = e.lineno
    for fr in traceback.extract_tb(e.__traceback__):
        if str(Path(fr.filename).resolve()) == p:
            line = fr.lineno
    where = f"{path}, line {line}" if line is not None else str(path)
    return EpsrigError(f"effect file {where}: {what + ': ' if what else ''}{type(e).__name__}: {e}")


@dataclass
class Param:
    """One effect parameter. `linear=True`: T_extra is linear in it (fitted by least squares);
    otherwise it is searched over `grid` and refined within `bounds`. `fixed=True`: not fitted, set
    from the data by the effect's `init_fixed(sig)` (e.g. a reference temperature)."""

    name: str
    unit: str
    init: float
    typical: str = ""
    bounds: tuple[float, float] = (-math.inf, math.inf)
    linear: bool = True
    grid: tuple[float, ...] = ()
    integer: bool = False
    fixed: bool = False
    doc: str = ""


@dataclass
class Effect:
    """A model effect (see the module docstring for the interface)."""

    name: str
    summary: str
    doc: str
    equation: str
    params: list[Param]
    uses: tuple[str, ...] = ()
    #: plain-language hint used by `diagnose` ("static friction rises at low speed")
    hint: str = ""
    #: the term changes the friction level T_fs (scaled by the friction direction u)
    friction_level: bool = False
    #: columns(sig, nl) -> {linear param name: array}
    columns_fn: Callable | None = None
    #: term(sig, p) -> array; default: sum of the columns
    term_fn: Callable | None = None
    estimator_term_fn: Callable | None = None
    update_params_fn: Callable | None = None
    #: signals_fn(sig, p) -> {signal name: corrected array}: signal corrections the estimator applies
    #: to its inputs before the observer (e.g. signal_delay predicts a late omega_rot forward)
    signals_fn: Callable | None = None
    init_fixed_fn: Callable | None = None
    #: rest_columns(sig, nl) -> {linear param name: array}: what the effect adds to the zero reading
    #: r * T_sen (Nm, motor side) at rest with the wheel released and no external torque (the
    #: preload-id `zero` step), where the true value is zero; None: the effect does not show there
    #: (a friction-level term is carried by the then indeterminate static friction)
    rest_columns_fn: Callable | None = None
    source: str = "built-in"
    extra: dict = field(default_factory=dict)

    @contextlib.contextmanager
    def _user_code(self, fn: str) -> Iterator[None]:
        """Exceptions from the functions of a user-defined effect become one line naming its file."""
        if self.source == "built-in":
            yield
            return
        try:
            yield
        except EpsrigError:
            raise
        except (Exception, SystemExit) as e:  # noqa: BLE001 - user code: one line naming the file and line
            raise user_code_error(e, self.source, f"{self.name}.{fn}") from e

    # -- parameters --------------------------------------------------------------------------------
    @property
    def linear_params(self) -> list[Param]:
        return [p for p in self.params if p.linear and not p.fixed]

    @property
    def nonlinear_params(self) -> list[Param]:
        return [p for p in self.params if not p.linear and not p.fixed]

    @property
    def fixed_params(self) -> list[Param]:
        return [p for p in self.params if p.fixed]

    def defaults(self) -> dict[str, float]:
        return {p.name: float(p.init) for p in self.params}

    def init_fixed(self, sig: dict) -> dict[str, float]:
        if self.init_fixed_fn is None:
            return {p.name: float(p.init) for p in self.fixed_params}
        with self._user_code("init_fixed_fn"):
            return {k: float(v) for k, v in self.init_fixed_fn(sig).items()}

    # -- model -------------------------------------------------------------------------------------
    def columns(self, sig: dict, nl: dict[str, float]) -> dict[str, np.ndarray]:
        if self.columns_fn is None:
            return {}
        n = len(sig["t"])
        with self._user_code("columns_fn"):
            cols = self.columns_fn(sig, nl)
            return {k: np.broadcast_to(np.asarray(v, dtype=float), (n,)) for k, v in cols.items()}

    def rest_columns(self, sig: dict, nl: dict[str, float]) -> dict[str, np.ndarray]:
        if self.rest_columns_fn is None:
            return {}
        n = len(sig["t"])
        with self._user_code("rest_columns_fn"):
            cols = self.rest_columns_fn(sig, nl)
            return {k: np.broadcast_to(np.asarray(v, dtype=float), (n,)) for k, v in cols.items()}

    def term(self, sig: dict, p: dict[str, float]) -> np.ndarray:
        """T_extra (Nm, motor side) of this effect with parameters `p`, for the model and the fit."""
        full = {**self.defaults(), **p}
        if self.term_fn is not None:
            with self._user_code("term_fn"):
                return np.asarray(self.term_fn(sig, full), dtype=float)
        out = np.zeros(len(sig["t"]))
        for k, col in self.columns(sig, full).items():
            out = out + full[k] * col
        return out

    def estimator_term(self, sig: dict, p: dict[str, float]) -> np.ndarray:
        """T_extra the rack-force estimator adds (default: `term`; zero for effects that act only
        through `update_params`)."""
        if self.estimator_term_fn is not None:
            with self._user_code("estimator_term_fn"):
                return np.asarray(self.estimator_term_fn(sig, {**self.defaults(), **p}), dtype=float)
        return self.term(sig, p)

    def correct_signals(self, sig: dict, p: dict[str, float]) -> dict[str, np.ndarray]:
        if self.signals_fn is None:
            return {}
        with self._user_code("signals_fn"):
            return self.signals_fn(sig, {**self.defaults(), **p})

    def update_params(self, eps, p: dict[str, float]):
        """EpsParams with this effect's parameter changes applied (a copy)."""
        if self.update_params_fn is None:
            return eps
        with self._user_code("update_params_fn"):
            return self.update_params_fn(eps, {**self.defaults(), **p})

    def describe(self) -> dict:
        return {
            "name": self.name, "summary": self.summary, "doc": self.doc, "equation": self.equation,
            "uses": list(self.uses), "source": self.source,
            "params": [{"name": p.name, "unit": p.unit, "init": p.init, "typical": p.typical,
                        "linear": p.linear, "fixed": p.fixed, "doc": p.doc} for p in self.params],
        }


# ---------------------------------------------------------------------------------------------------
# derived signals shared by all effects
TAU_DERIV = 0.004     # s     time constant of the causal filtered derivative
Z_SS = 0.02           # rad   presliding angle of the friction direction (about T_fs / sigma0, eq. 2)


@njit(cache=True)
def _filt_deriv(x, dt, tau):
    """Causal derivative of a first-order low-pass (s / (tau s + 1)), exact discretisation."""
    n = x.shape[0]
    out = np.zeros(n)
    if n == 0:
        return out
    a = math.exp(-dt / tau)
    xf = x[0]
    for k in range(1, n):
        xf_new = a * xf + (1.0 - a) * x[k]
        out[k] = (xf_new - xf) / dt
        xf = xf_new
    return out


@njit(cache=True)
def _friction_direction(omega, dt, z_ss, u0):
    """Friction direction u in [-1, 1]: the normalised LuGre bristle state of eq. (2a),
    u = sigma0 z / T_fs, with the presliding angle z_ss = T_fs / sigma0 per sample:
    du/dt = (omega - |omega| u) / z_ss, exact update per sample. In gross sliding u = sign(omega);
    at standstill it holds its value (no chatter on speed noise)."""
    n = omega.shape[0]
    out = np.empty(n)
    u = u0
    for k in range(n):
        w = omega[k]
        zs = z_ss[k] if z_ss[k] > 1e-6 else 1e-6
        if w > 0.0:
            u = 1.0 + (u - 1.0) * math.exp(-w * dt / zs)
        elif w < 0.0:
            u = -1.0 + (u + 1.0) * math.exp(w * dt / zs)
        out[k] = u
    return out


def presliding_angle(omega, F_r, params) -> np.ndarray:
    """z_ss = T_fs(omega, F_r) / sigma0 (rad), eq. (2a) with T_fs of eq. (3) from `params`."""
    f = params.friction
    aw, aF = np.abs(omega), np.abs(F_r)
    T_fs = np.where(omega >= 0, f.k0_pos + f.kw_pos * aw + f.kr_pos * aF, f.k0_neg + f.kw_neg * aw + f.kr_neg * aF)
    return np.asarray(T_fs / params.lugre.sigma0, float)


def zero_phase_deriv(x, dt):
    """Zero-phase derivative (Savitzky-Golay, 2nd order over 9 samples): for offline fitting."""
    from scipy.signal import savgol_filter

    if len(x) < 9:
        return np.gradient(x, dt) if len(x) > 1 else np.zeros(len(x))
    return savgol_filter(x, 9, 2, deriv=1, delta=dt)


def derive(signals: dict, mech, causal: bool = True, params=None) -> dict:
    """The signal dict the effects see: the logged signals plus derived ones.

    Logged (as available): t, T_sen, T_em, omega_rot, phi_rot, F_r, x_r, delta_sw, omega_sw, temp.
    Derived: T_1m (eq. 1a), dt, u (friction direction), u_pos = max(u,0), u_neg = min(u,0),
    abs_omega, abs_F = |F_r|, domega, dT_sen, dT_em (causal filtered derivatives, TAU_DERIV),
    ddomega (backward difference of domega),
    x_n = x_r / x_r_max (or phi_rot / i_APA / x_r_max without x_r), theta (temp, or t without temp),
    and the mechanics i_APA, i_pi, J_1m, x_r_max, r = i_pi / i_APA.
    `params` (EpsParams): the friction direction uses the load-dependent presliding angle
    T_fs/sigma0 of these parameters (else the fixed Z_SS).
    `causal=True` (estimator path, online and offline): derivatives by the causal filter, as the
    online estimator can compute them; `causal=False` (fitting, comparison): zero-phase derivatives,
    so that the torque balance of eq. (1d) is not biased by the filter lag (J_1m tau d2omega/dt2).
    All arrays are float64 of one length. Works on whole logs and on short online buffers alike.
    """
    t = np.asarray(signals["t"], dtype=float)
    n = len(t)
    sig: dict = {}
    for k, v in signals.items():
        if isinstance(v, str):
            continue
        a = np.asarray(v)
        if a.shape == (n,) and a.dtype.kind in "fiub":
            sig[k] = a.astype(float)
    dt = float(np.median(np.diff(t))) if n > 1 else 1e-3
    if not (dt > 0):
        dt = 1e-3
    sig["dt"] = dt
    for k in ("i_APA", "i_pi", "J_1m", "x_r_max"):
        sig[k] = float(getattr(mech, k))
    sig["r"] = sig["i_pi"] / sig["i_APA"]
    z = np.zeros(n)
    for k in ("T_sen", "T_em", "omega_rot"):
        sig.setdefault(k, z)
    sig["T_1m"] = sig["T_em"] + sig["r"] * sig["T_sen"]
    if "phi_rot" not in sig:
        sig["phi_rot"] = np.concatenate([[0.0], np.cumsum(sig["omega_rot"][1:]) * dt])
    if "F_r" not in sig:
        sig["F_r"] = z
    w = np.nan_to_num(sig["omega_rot"])
    if params is not None:
        zss = presliding_angle(w, np.nan_to_num(sig["F_r"]), params)
        sig["T_fs_ref"] = zss * params.lugre.sigma0
    else:
        zss = np.full(n, Z_SS)
        sig["T_fs_ref"] = np.full(n, Z_SS * 4.5)
    u = _friction_direction(w, dt, np.ascontiguousarray(zss, dtype=float), 0.0)
    sig["u"] = u
    sig["u_pos"] = np.maximum(u, 0.0)
    sig["u_neg"] = np.minimum(u, 0.0)
    sig["abs_omega"] = np.abs(w)
    sig["abs_F"] = np.abs(np.nan_to_num(sig["F_r"]))
    D = (lambda x: _filt_deriv(x, dt, TAU_DERIV)) if causal else (lambda x: zero_phase_deriv(x, dt))
    sig["domega"] = D(w)
    sig["dT_sen"] = D(np.nan_to_num(sig["T_sen"]))
    sig["dT_em"] = D(np.nan_to_num(sig["T_em"]))
    dd = np.zeros(n)
    if causal:
        dd[1:] = np.diff(sig["domega"]) / dt
    elif n > 1:
        dd = np.gradient(sig["domega"], dt)
    sig["ddomega"] = dd
    x = sig.get("x_r")
    if x is None or not np.all(np.isfinite(x)):
        x = (sig["phi_rot"] - sig["phi_rot"][0]) / sig["i_APA"] if n else z
    sig["x_n"] = np.nan_to_num(x) / sig["x_r_max"]
    temp = sig.get("temp")
    if temp is not None and n and np.all(np.isfinite(temp)):
        sig["theta"] = temp
        sig["theta_unit"] = "degC"
    else:
        sig["theta"] = t
        sig["theta_unit"] = "s"
    return sig
