"""Effect library (issue 7): named physical terms that extend the baseline friction/plant model.

    from estimator.effects import library, get_effect, effect_terms, apply_effect_params
    lib = library(["my_effect.py"])           # built-ins plus user-defined effects
    eff = lib["stribeck"]; eff.describe()
    T_extra = effect_terms(params, signals)   # per-sample torque for estimate_log_arrays(T_extra=)
    params2 = apply_effect_params(params)     # parameter changes (inertia_error -> J_1m)

User-defined effects: a Python file defining `Effect` instances (module attribute `EFFECT`,
`EFFECTS`, or any module-level `Effect`), loaded with `--effect-file FILE.py` or recorded as
`[[effects]] file = "..."` in a params file. See docs/sections/80-compare-diagnose-effects.md.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError

from .builtin import BUILTIN
from .core import TAU_DERIV, Effect, Param, derive, presliding_angle, user_code_error
from .signals import EFFECT_INPUTS, TickSignals, effect_signals, log_effect_signals, tick_signals

__all__ = ["Effect", "Param", "derive", "library", "get_effect", "load_effect_file", "entries_of",
           "effect_terms", "apply_effect_params", "OnlineEffects", "EffectEstimator", "estimate_with_effects",
           "corrected_signals", "EFFECT_INPUTS", "TickSignals", "effect_signals", "log_effect_signals",
           "tick_signals",
           "BUILTIN"]

_FILE_CACHE: dict[str, list[Effect]] = {}


def load_effect_file(path: str | Path) -> list[Effect]:
    """Import a user-defined effect file and return the `Effect` objects it defines."""
    p = Path(path).expanduser().resolve()
    key = str(p)
    if key in _FILE_CACHE:
        return _FILE_CACHE[key]
    if not p.is_file():
        raise EpsrigError(f"effect file {path}: no such file")
    name = "epsrig_user_effect_" + hashlib.sha1(key.encode()).hexdigest()[:10]
    spec = importlib.util.spec_from_file_location(name, p)
    mod = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(mod)
    except (Exception, SystemExit) as e:  # noqa: BLE001 - user code: one line naming the file and line
        raise user_code_error(e, p) from e
    found: list[Effect] = []
    if isinstance(getattr(mod, "EFFECT", None), Effect):
        found.append(mod.EFFECT)
    for e in getattr(mod, "EFFECTS", []) or []:
        if isinstance(e, Effect) and e not in found:
            found.append(e)
    for v in vars(mod).values():
        if isinstance(v, Effect) and v not in found:
            found.append(v)
    if not found:
        raise EpsrigError(f"effect file {path}: defines no estimator.effects.Effect (set EFFECT = Effect(...))")
    for e in found:
        _check_effect(e, path)
        e.source = str(p)
    _FILE_CACHE[key] = found
    return found


def _check_effect(e: Effect, path) -> None:
    if not e.name or not e.name.replace("_", "").isalnum():
        raise EpsrigError(f"effect file {path}: effect name {e.name!r} must be letters, digits and _")
    if e.columns_fn is None and e.term_fn is None:
        raise EpsrigError(f"effect file {path}: effect {e.name!r} needs columns_fn or term_fn")
    if e.term_fn is not None and e.columns_fn is None:
        for p in e.params:  # a pure term_fn effect is fitted non-linearly in all its params
            if not p.fixed:
                p.linear = False


def library(effect_files: list[str | Path] | tuple = ()) -> dict[str, Effect]:
    """All effects by name: built-ins, then user files (a user effect may not reuse a built-in name)."""
    lib = {e.name: e for e in BUILTIN}
    for f in effect_files or ():
        for e in load_effect_file(f):
            if e.name in lib and lib[e.name].source == "built-in":
                raise EpsrigError(f"effect file {f}: {e.name!r} is a built-in effect name; choose another")
            lib[e.name] = e
    return lib


def get_effect(name: str, effect_files=(), file: str | None = None) -> Effect:
    lib = library(list(effect_files) + ([file] if file else []))
    if name not in lib:
        raise EpsrigError(f"unknown effect {name!r} (known: {', '.join(sorted(lib))}; see `epsrig effects`)")
    return lib[name]


def entries_of(params) -> list[tuple[Effect, dict[str, float]]]:
    """The (effect, parameter values) pairs recorded in `params.effects` ([[effects]] entries)."""
    out = []
    for ent in params.effects:
        eff = get_effect(ent.name, file=ent.file)
        vals = {**eff.defaults(), **{k: float(v) for k, v in ent.params.items()}}
        unknown = set(ent.params) - {p.name for p in eff.params}
        if unknown:
            raise EpsrigError(f"[[effects]] {ent.name}: unknown parameter(s) {', '.join(sorted(unknown))}")
        out.append((eff, vals))
    return out


def apply_effect_params(params):
    """EpsParams with the parameter changes of its effects applied (e.g. inertia_error -> J_1m)."""
    for eff, vals in entries_of(params):
        params = eff.update_params(params, vals)
    return params


def effect_terms(params, signals: dict, F_r=None, estimator: bool = True, causal: bool = True) -> np.ndarray:
    """Sum of the effects' T_extra (Nm, motor side) per sample for the signals of one log.

    `F_r`: the rack force the load-dependent terms use (the estimator passes its own estimate; the
    model-vs-measurement comparison the measured F_r). `estimator=True` gives the terms the
    estimator adds (inertia_error then acts through J_1m instead). `causal=False`: zero-phase
    derivatives (offline model-vs-measurement comparison)."""
    ents = entries_of(params)
    n = len(signals["t"])
    if not ents:
        return np.zeros(n)
    s = dict(signals)
    if F_r is not None:
        s["F_r"] = np.asarray(F_r, float)
    sig = derive(s, params.mechanics, causal=causal, params=params)
    total = np.zeros(n)
    for eff, vals in ents:
        total += np.nan_to_num(np.asarray(eff.estimator_term(sig, vals) if estimator else eff.term(sig, vals), float))
    return total


def corrected_signals(params, signals: dict) -> dict:
    """The estimator's input signals with the effects' corrections (e.g. a late omega_rot predicted
    forward by its delay with the causal filtered derivative)."""
    ents = [(e, v) for e, v in entries_of(params) if e.signals_fn is not None]
    if not ents:
        return signals
    sig = derive(signals, params.mechanics, params=params)
    out = dict(signals)
    for eff, vals in ents:
        out.update(eff.correct_signals(sig, vals))
    return out


def estimate_with_effects(params, signals: dict, fc: bool = True, passes: int = 2, **kw) -> dict:
    """Offline rack-force estimate with the params' effects (E's `estimate_log_arrays` + T_extra).

    Load-dependent terms use the estimator's own F_r_hat (as online, where the previous sample's
    estimate is used): pass 1 runs with the terms evaluated at F_r = 0 ... pass n at the previous
    pass's F_r_hat. With no effects this is exactly `estimate_log_arrays(params, signals, fc)`."""
    from estimator import estimate_log_arrays

    p2 = apply_effect_params(params)
    if not params.effects:
        return estimate_log_arrays(params, signals, fc, **kw)
    n = len(signals["t"])
    signals = corrected_signals(params, signals)
    F_hat = np.zeros(n)
    out = None
    for _ in range(max(1, passes)):
        T_extra = effect_terms(params, signals, F_r=F_hat)
        out = estimate_log_arrays(p2, signals, fc, T_extra=T_extra, **kw)
        F_hat = np.nan_to_num(np.asarray(out["F_r_hat"], float))
    out["T_extra"] = T_extra
    return out


class OnlineEffects:
    """Per-sample T_extra for the online estimator (procedure engine): the same formulas as
    `derive()` + the effects' `estimator_term`, with the causal filter states kept here.

        fx = OnlineEffects(params)          # None-cost when params.effects is empty (fx.active False)
        T_extra = fx.step(t, tick_signals(rd), F_r=F_r_hat_prev)
        F_r_hat, T_f_hat = est.step(T_sen, T_em, omega_rot, phi_rot, T_extra=T_extra)
    `signals`: the tick's values by name (`effect_signals` keeps the EFFECT_INPUTS ones, as offline);
    the measured F_r among them is not used: load-dependent terms see `F_r` (the estimate).
    Use `apply_effect_params(params)` for the Estimator itself (inertia_error changes J_1m).
    After `step`, `fx.corrections` holds corrected inputs (e.g. {"omega_rot": ...} for a late speed)
    to pass to `est.step` instead of the raw ones."""

    def __init__(self, params, fs: float = 1000.0):
        self.entries = entries_of(params)
        self.active = bool(self.entries)
        self.mech = params.mechanics
        self.params = params
        self.dt = 1.0 / fs
        self.a = math.exp(-self.dt / TAU_DERIV)
        self._init = False
        self.u = 0.0
        self.corrections: dict[str, float] = {}

    def _deriv(self, name: str, x: float) -> float:
        xf = self._xf.get(name)
        if xf is None:
            self._xf[name] = x
            return 0.0
        xn = self.a * xf + (1.0 - self.a) * x
        self._xf[name] = xn
        return (xn - xf) / self.dt

    def step(self, t: float, signals: Mapping[str, float], F_r: float = 0.0) -> float:
        if not self.active:
            return 0.0
        sig = effect_signals(t, signals)
        def val(k):
            return float(sig[k][0]) if k in sig else math.nan
        phi_rot = val("phi_rot")
        if not self._init:
            self._xf: dict[str, float] = {}
            self._domega_prev = 0.0
            self._phi0 = phi_rot if math.isfinite(phi_rot) else 0.0
            self._init = True
        m = self.mech
        w = 0.0 if not math.isfinite(val("omega_rot")) else val("omega_rot")
        F = 0.0 if not math.isfinite(F_r) else float(F_r)
        zs = max(float(presliding_angle(np.array([w]), np.array([F]), self.params)[0]), 1e-6)
        if w > 0:
            self.u = 1.0 + (self.u - 1.0) * math.exp(-w * self.dt / zs)
        elif w < 0:
            self.u = -1.0 + (self.u + 1.0) * math.exp(w * self.dt / zs)
        dom = self._deriv("omega", w)
        ddom = (dom - self._domega_prev) / self.dt
        self._domega_prev = dom
        Ts = 0.0 if not math.isfinite(val("T_sen")) else val("T_sen")
        Te = 0.0 if not math.isfinite(val("T_em")) else val("T_em")
        x_r, temp = val("x_r"), val("temp")
        x = x_r if math.isfinite(x_r) else (phi_rot - self._phi0) / m.i_APA
        u = self.u
        r = m.i_pi / m.i_APA
        a1 = lambda v: np.array([v], dtype=float)  # noqa: E731
        sig.update({"T_sen": a1(Ts), "T_em": a1(Te), "omega_rot": a1(w), "phi_rot": a1(phi_rot),
                    "F_r": a1(F), "x_r": a1(x), "temp": a1(temp), "dt": self.dt, "i_APA": m.i_APA,
                    "i_pi": m.i_pi, "J_1m": m.J_1m, "x_r_max": m.x_r_max, "r": r, "T_1m": a1(Te + r * Ts),
                    "u": a1(u), "u_pos": a1(max(u, 0.0)), "u_neg": a1(min(u, 0.0)), "abs_omega": a1(abs(w)),
                    "abs_F": a1(abs(F)), "domega": a1(dom), "ddomega": a1(ddom),
                    "dT_sen": a1(self._deriv("T_sen", Ts)), "dT_em": a1(self._deriv("T_em", Te)),
                    "x_n": a1(x / m.x_r_max), "T_fs_ref": a1(zs * self.params.lugre.sigma0),
                    "theta": a1(temp if math.isfinite(temp) else t)})
        total = 0.0
        self.corrections = {}
        for eff, vals in self.entries:
            v = float(np.asarray(eff.estimator_term(sig, vals), float).reshape(-1)[0])
            if math.isfinite(v):
                total += v
            for k, arr in eff.correct_signals(sig, vals).items():
                self.corrections[k] = float(np.asarray(arr).reshape(-1)[0])
        return total


class EffectEstimator:
    """The online estimator with the params' effects: `Estimator(apply_effect_params(params))` fed
    with `T_extra` and corrected inputs from `OnlineEffects`, the load-dependent terms evaluated at
    the previous sample's F_r_hat. With no effects it is exactly `Estimator(params, fs, fc)`.

        est = EffectEstimator(params, fs=1000.0, fc=True)
        F_r_hat, T_f_hat = est.step_tick(rd)            # rd: a tick's signals (TickSignals)
    """

    def __init__(self, params, fs: float | None = None, fc: bool = True, **kw):
        from estimator import Estimator

        self.params = params
        self.fx = OnlineEffects(params, fs=fs or params.estimator.fs)
        self.est = Estimator(apply_effect_params(params) if params.effects else params, fs=fs, fc=fc, **kw)
        self._F = 0.0

    def __getattr__(self, name):  # output(), k0, reset() ... of the wrapped estimator
        return getattr(self.est, name)

    def step_tick(self, rd: TickSignals) -> tuple[float, float]:
        """One tick of the run: every EFFECT_INPUTS signal of `rd` reaches the effects."""
        return self.step(rd.t, tick_signals(rd))

    def step(self, t: float, signals: Mapping[str, float], T_extra: float = 0.0, F_r: float = math.nan):
        """One sample from the signals by name (T_sen, T_em, omega_rot, phi_rot and what effects use);
        `F_r`: the measured rack force for the adaptation's centre check only (see Estimator.step)."""
        g = signals.get
        T_sen, T_em, omega_rot, phi_rot = g("T_sen", math.nan), g("T_em", math.nan), g("omega_rot", math.nan), \
            g("phi_rot", math.nan)
        if not self.fx.active:
            return self.est.step(T_sen, T_em, omega_rot, phi_rot, T_extra=T_extra, F_r=F_r)
        Tx = self.fx.step(t, signals, F_r=self._F)
        w = self.fx.corrections.get("omega_rot", omega_rot)
        F_hat, T_hat = self.est.step(T_sen, T_em, w, phi_rot, T_extra=T_extra + Tx, F_r=F_r)
        if math.isfinite(F_hat):
            self._F = F_hat
        return F_hat, T_hat
