"""The effect interface: a named physical term added to the 1-mass friction/plant model.

Sign convention (the same as `T_f` in paper eq. 1d): an effect contributes a torque `T_extra`
(Nm, motor side) on the same side of the balance as the friction,

    J_1m * domega_rot/dt = T_1m - F_r / i_APA - T_f,1m - T_extra          (eq. 1d + effect)

so the friction measured through the torque balance, `T_f,meas = T_1m - F_r/i_APA - J_1m*domega`,
is modelled as `T_f(eq. 2/3) + T_extra`. An effect may also change model parameters
(`updated_params_of`, e.g. `inertia_error` changes `J_1m`).

An effect is an `Effect`: `name`, `summary` (one line), `doc` (the physics in one paragraph),
`equation` (text), `params` (a list of `Param`: name, unit, initial value, typical range, bounds,
`linear`), `uses` (the logged signals it reads), and the model as methods with defaults that a
subclass overrides where its physics differs:

  * `columns_of(sig, nl)`: for the *linear* params, the regressor column of each (T_extra is
    `sum(p[k] * column[k])`), given the values `nl` of the non-linear params;
  * `term_of(sig, p)`: the general form (default: the sum of the columns);
  * `estimator_term_of(sig, p)`: what the estimator adds (default: `term_of`);
  * `corrections_of(sig, p)`: corrected estimator inputs (default: none);
  * `updated_params_of(eps, p)`: EpsParams with the effect's parameter changes (default: unchanged);
  * `fixed_values_of(sig)`: the `fixed` params from the data (default: their initial values);
  * `rest_columns_of(sig, nl)`: what it adds to the zero check at rest (default: nothing).

The public methods (`columns`, `term`, ...) call these and turn an exception in a user file's code
into one line naming the file. A user effect file may instead pass the functions as keywords,
`Effect(..., columns_fn=f)` (see `FUNCTION_HOOKS`), which is the form docs/how-to/add-an-effect.md
documents. `sig` is the dict of derived signals built by `derived.derive()`.
"""

from __future__ import annotations

import contextlib
import functools
import math
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError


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
    from the data by the effect's `fixed_values_of(sig)` (e.g. a reference temperature)."""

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


#: the keyword functions of `Effect(...)` (a user file's form) -> the method each one provides
FUNCTION_HOOKS = {"columns_fn": "columns_of", "term_fn": "term_of", "estimator_term_fn": "estimator_term_of",
                  "signals_fn": "corrections_of", "update_params_fn": "updated_params_of",
                  "init_fixed_fn": "fixed_values_of", "rest_columns_fn": "rest_columns_of"}
_DESCRIPTION = ("name", "summary", "doc", "equation", "params", "uses", "hint", "friction_level", "source")


def _column(v, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return a if a.shape == (n,) else np.broadcast_to(a, (n,))  # broadcast_to costs ~10 us a call


def _column_dict(cols: dict, n: int) -> dict[str, np.ndarray]:
    return {k: _column(v, n) for k, v in cols.items()}


class Effect:
    """A model effect (see the module docstring). Subclass it and override the `*_of` methods, or
    pass their functions as keywords (`FUNCTION_HOOKS`)."""

    name: str = ""
    summary: str = ""
    doc: str = ""
    equation: str = ""
    params: list[Param] = []
    uses: tuple[str, ...] = ()
    #: plain-language hint used by `diagnose` ("static friction rises at low speed")
    hint: str = ""
    #: the term changes the friction level T_fs (scaled by the friction direction u)
    friction_level: bool = False
    #: the term is linear in the linear params through `columns_of` (False: only `term_of`, and
    #: every non-fixed param is searched)
    has_columns: bool = True
    #: `rest_columns_of` predicts the zero reading r * T_sen at rest with the wheel released (the
    #: preload-id `zero` step), where the true value is zero; False: the effect does not show there
    #: (a friction-level term is carried by the then indeterminate static friction)
    shows_at_rest: bool = False
    #: `updated_params_of` changes the model parameters (then the estimator sees them, not T_extra)
    changes_params: bool = False
    #: `corrections_of` corrects estimator inputs (e.g. signal_delay predicts a late omega_rot forward)
    corrects_signals: bool = False
    #: "built-in", or the path of the user file that defines it
    source: str = "built-in"

    def __init__(self, name: str | None = None, summary: str | None = None, doc: str | None = None,
                 equation: str | None = None, params: list[Param] | None = None,
                 uses: tuple[str, ...] | None = None, hint: str | None = None,
                 friction_level: bool | None = None, source: str | None = None,
                 extra: dict | None = None, **functions):
        given = dict(zip(_DESCRIPTION, (name, summary, doc, equation, params, uses, hint, friction_level,
                                        source), strict=True))
        for k, v in given.items():
            if v is not None:
                setattr(self, k, v)
        self.params = list(self.params)
        self.uses = tuple(self.uses)
        self.extra = dict(extra or {})
        unknown = sorted(set(functions) - set(FUNCTION_HOOKS))
        if unknown:
            raise TypeError(f"Effect() got unexpected keyword argument(s) {', '.join(unknown)}")
        functions = {k: f for k, f in functions.items() if f is not None}
        for key, f in functions.items():
            setattr(self, FUNCTION_HOOKS[key], f)  # the function stands in for the method
        if functions:
            self.has_columns = "columns_fn" in functions
            self.shows_at_rest = "rest_columns_fn" in functions
            self.changes_params = "update_params_fn" in functions
            self.corrects_signals = "signals_fn" in functions
        self.has_model = bool(functions.keys() & {"columns_fn", "term_fn"}) or not functions

    def __repr__(self) -> str:
        return f"Effect({self.name!r}, source={self.source!r})"

    # -- the model (override in a subclass) ----------------------------------------------------------
    def columns_of(self, sig: dict, nl: dict[str, float]) -> dict:
        return {}

    def term_of(self, sig: dict, p: dict[str, float]):
        out = np.zeros(len(sig["t"]))
        for k, col in self.columns(sig, p).items():
            out = out + p[k] * col
        return out

    def estimator_term_of(self, sig: dict, p: dict[str, float]):
        return self.term(sig, p)

    def corrections_of(self, sig: dict, p: dict[str, float]) -> dict:
        return {}

    def updated_params_of(self, eps, p: dict[str, float]):
        return eps

    def fixed_values_of(self, sig: dict) -> dict:
        return {q.name: float(q.init) for q in self.fixed_params}

    def rest_columns_of(self, sig: dict, nl: dict[str, float]) -> dict:
        return {}

    # -- what the fit, the comparison and the estimator call -----------------------------------------
    def _user_code(self, fn: str) -> contextlib.AbstractContextManager:
        """Exceptions from the functions of a user-defined effect become one line naming its file.
        (Built-in effects get a no-op guard: the online estimator calls it for every term each tick.)"""
        return contextlib.nullcontext() if self.source == "built-in" else self._guard(fn)

    @contextlib.contextmanager
    def _guard(self, fn: str) -> Iterator[None]:
        try:
            yield
        except EpsrigError:
            raise
        except (Exception, SystemExit) as e:  # noqa: BLE001 - user code: one line naming the file and line
            raise user_code_error(e, self.source, f"{self.name}.{fn}") from e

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

    @functools.cached_property
    def _param_names(self) -> frozenset[str]:
        return frozenset(q.name for q in self.params)

    def _with_defaults(self, p: dict[str, float]) -> dict[str, float]:
        if p.keys() >= self._param_names:
            return p  # already complete (`entries_of` merges the defaults in): no copy per tick
        return {**self.defaults(), **p}

    def init_fixed(self, sig: dict) -> dict[str, float]:
        with self._user_code("init_fixed_fn"):
            return {k: float(v) for k, v in self.fixed_values_of(sig).items()}

    def columns(self, sig: dict, nl: dict[str, float]) -> dict[str, np.ndarray]:
        with self._user_code("columns_fn"):
            return _column_dict(self.columns_of(sig, nl), len(sig["t"]))

    def rest_columns(self, sig: dict, nl: dict[str, float]) -> dict[str, np.ndarray]:
        with self._user_code("rest_columns_fn"):
            return _column_dict(self.rest_columns_of(sig, nl), len(sig["t"]))

    def term(self, sig: dict, p: dict[str, float]) -> np.ndarray:
        """T_extra (Nm, motor side) of this effect with parameters `p`, for the model and the fit."""
        with self._user_code("term_fn"):
            return np.asarray(self.term_of(sig, self._with_defaults(p)), dtype=float)

    def estimator_term(self, sig: dict, p: dict[str, float]) -> np.ndarray:
        """T_extra the rack-force estimator adds (zero for effects that act only through
        `updated_params_of`)."""
        with self._user_code("estimator_term_fn"):
            return np.asarray(self.estimator_term_of(sig, self._with_defaults(p)), dtype=float)

    def correct_signals(self, sig: dict, p: dict[str, float]) -> dict[str, np.ndarray]:
        with self._user_code("signals_fn"):
            return self.corrections_of(sig, self._with_defaults(p))

    def update_params(self, eps, p: dict[str, float]):
        """EpsParams with this effect's parameter changes applied (a copy)."""
        with self._user_code("update_params_fn"):
            return self.updated_params_of(eps, self._with_defaults(p))

    def describe(self) -> dict:
        return {
            "name": self.name, "summary": self.summary, "doc": self.doc, "equation": self.equation,
            "uses": list(self.uses), "source": self.source,
            "params": [{"name": p.name, "unit": p.unit, "init": p.init, "typical": p.typical,
                        "linear": p.linear, "fixed": p.fixed, "doc": p.doc} for p in self.params],
        }
