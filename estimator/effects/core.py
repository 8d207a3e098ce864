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

What `diagnose` advises on the effect and what `fit friction --with` does besides the joint fit
are hooks of the same kind, with defaults that do nothing, so that an effect file carries them too:

  * `excitation_of(data)`: whether the logs move the effect's regressor enough to tell it, as the
    record `{"excited", "value", "threshold", "figure"}` (None: no requirement); `data` is an
    `ExcitationData`;
  * `experiment`: the run that excites it (an `Experiment`), with the flags `breaks_confound`,
    `breaks_any` and `no_procedure_excites` that say what that run separates;
  * `experiment_changes_of(procedure, row)`: once the diagnosis names the effect (its candidate
    `row`), the parameters a suggested run of `procedure` needs changed, and why;
  * `cautions_of(params, row, named)`: what the user should know about a refit with it;
  * `refit_step_of(params, logs)`: a fit of its own after the joint one (a `RefitStep`), on the
    dynamic logs (`RecordedLog`).

The public methods (`columns`, `term`, ...) call these and turn an exception in a user file's code
into one line naming the file. A user effect file may instead pass the functions as keywords,
`Effect(..., columns_fn=f)` (see `FUNCTION_HOOKS`), which is the form docs/how-to/add-an-effect.md
documents. `sig` is the dict of derived signals built by `derived.derive()`.

The hooks take plain arrays and small protocols defined here (`ExcitationData`, `RecordedLog`)
rather than identification's prepared logs: `estimator` sits below `identification` in the layers,
so identification adapts its logs to these seams and the effects stay importable on their own.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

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


class ExcitationData(Protocol):
    """The logs of a diagnosis as an excitation check reads them (identification implements it)."""

    #: s, the duration of one sliding block
    block_s: float
    #: blocks of the preload-id zero check (at rest, steering wheel released, no force)
    zero_blocks: int

    def sliding(self, name: str) -> np.ndarray | None:
        """Block means of signal `name` over the gross-sliding blocks of all logs; None when a log
        lacks it."""

    def constant(self, name: str) -> float:
        """A constant of the derived signals: the mechanics (`J_1m`, `i_APA`, `x_r_max`, `r`) or `dt`."""

    def full_rate(self) -> list[tuple[dict, np.ndarray]]:
        """Per log, sliding or not: the derived signals at full rate and the mask of usable samples."""


class RecordedLog(Protocol):
    """A log as a refit step reads it: its `name` (path) and `raw`, the signals as read (what the
    rack-force estimator sees, and the load cell's F_r), and the offline estimator's rack-force
    error on it for given EpsParams (the caller runs the estimator: the effect library sits below it)."""

    name: str
    raw: dict

    def rack_force_error(self, params) -> np.ndarray:
        """F_r - F_r_hat (N) per sample of the estimator (paper Fig. 8) run with `params`."""
        ...


def _set_value(v: Any) -> str:
    """A `--set` value as the command line takes it: text as it is, numbers and lists as JSON."""
    return v if isinstance(v, str) else json.dumps(list(v) if isinstance(v, tuple) else v)


@dataclass
class Experiment:
    """The run that excites an effect: `procedure` (`epsrig procedures`), its `params` (the `--set`
    values; numbers and lists are written as the command line takes them) and `quick`, a short
    variant for `investigate --quick` on the simulated rig (None: none that still excites it)."""

    procedure: str
    params: dict[str, str] = field(default_factory=dict)
    quick: dict[str, str] | None = None

    def __post_init__(self):
        self.params = {str(k): _set_value(v) for k, v in dict(self.params).items()}
        if self.quick is not None:
            self.quick = {str(k): _set_value(v) for k, v in dict(self.quick).items()}


@dataclass
class RefitStep:
    """What an effect's own refit step gives: the `params` (EpsParams) with its result, the entries
    it adds to `fit friction`'s JSON document and the notes for the user."""

    params: Any
    doc: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


#: the keyword functions of `Effect(...)` (a user file's form) -> the method each one provides
FUNCTION_HOOKS = {"columns_fn": "columns_of", "term_fn": "term_of", "estimator_term_fn": "estimator_term_of",
                  "signals_fn": "corrections_of", "update_params_fn": "updated_params_of",
                  "init_fixed_fn": "fixed_values_of", "rest_columns_fn": "rest_columns_of",
                  "excitation_fn": "excitation_of", "experiment_changes_fn": "experiment_changes_of",
                  "cautions_fn": "cautions_of", "refit_step_fn": "refit_step_of"}
#: the hooks that describe what diagnose and the refit do with an effect, not its model
_ADVICE_HOOKS = {"excitation_fn", "experiment_changes_fn", "cautions_fn", "refit_step_fn"}
_ATTRIBUTES = ("name", "summary", "doc", "equation", "params", "uses", "hint", "friction_level", "source",
               "experiment", "breaks_confound", "breaks_any", "no_procedure_excites")
#: the keys of the record an excitation check returns (`Effect.excitation`)
EXCITATION_KEYS = ("excited", "value", "threshold", "figure")


def excitation_record(value: float, threshold: float, figure: str) -> dict:
    """The record of an excitation check whose figure must reach `threshold`."""
    return {"excited": value >= threshold, "value": value, "threshold": threshold, "figure": figure}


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
    #: the run that excites the effect when the logs do not (None: no procedure does)
    experiment: Experiment | None = None
    #: its experiment breaks its confound with the eq. (3) gains by design (a second load sign, a
    #: random schedule, the zero check, low speeds, force reversals at rest); otherwise (e.g.
    #: load_quadratic against kr: F^2 against |F| stay collinear on any load grid) only more data helps
    breaks_confound: bool = False
    #: its experiment breaks its confound with any other effect (a random schedule makes the time
    #: independent of every regressor that follows the schedule)
    breaks_any: bool = False
    #: unexcited, no procedure excites it (no procedure heats the gear): no suggestion for that,
    #: though its experiment may still separate it from others
    no_procedure_excites: bool = False

    def __init__(self, name: str | None = None, summary: str | None = None, doc: str | None = None,
                 equation: str | None = None, params: list[Param] | None = None,
                 uses: tuple[str, ...] | None = None, hint: str | None = None,
                 friction_level: bool | None = None, source: str | None = None,
                 extra: dict | None = None, experiment: Experiment | None = None,
                 breaks_confound: bool | None = None, breaks_any: bool | None = None,
                 no_procedure_excites: bool | None = None, **functions):
        given = dict(zip(_ATTRIBUTES, (name, summary, doc, equation, params, uses, hint, friction_level,
                                       source, experiment, breaks_confound, breaks_any, no_procedure_excites),
                         strict=True))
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
        model = functions.keys() - _ADVICE_HOOKS
        if model:
            self.has_columns = "columns_fn" in model
            self.shows_at_rest = "rest_columns_fn" in model
            self.changes_params = "update_params_fn" in model
            self.corrects_signals = "signals_fn" in model
        # a subclass has its model in its methods; `Effect(...)` given functions needs one of them
        self.has_model = bool(model & {"columns_fn", "term_fn"}) or not model and (
            type(self) is not Effect or not functions)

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

    # -- what diagnose advises and what the refit adds (override where the effect needs it) ----------
    def excitation_of(self, data: ExcitationData) -> dict | None:
        return None

    def experiment_changes_of(self, procedure: str, row: dict) -> tuple[dict, str] | None:
        return None

    def cautions_of(self, params, row: dict, named: list[str]) -> list[str]:
        return []

    def refit_step_of(self, params, logs: Sequence[RecordedLog]) -> RefitStep | None:
        return None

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

    def excitation(self, data: ExcitationData) -> dict | None:
        """How well the logs excite the effect's regressor: `{"excited", "value", "threshold",
        "figure"}` (the figure one line for the user, with what is needed), or None when the effect
        has no requirement the logs could miss."""
        with self._user_code("excitation_fn"):
            rec = self.excitation_of(data)
        if rec is None:
            return None
        missing = [k for k in EXCITATION_KEYS if k not in rec] if isinstance(rec, dict) else list(EXCITATION_KEYS)
        if missing:
            raise self._returns_error("excitation_fn", f"a dict with {', '.join(EXCITATION_KEYS)}, or None", rec)
        return {**rec, "excited": bool(rec["excited"]), "figure": str(rec["figure"])}

    def experiment_changes(self, procedure: str, row: dict) -> tuple[dict[str, str], str] | None:
        """For a suggested run of `procedure`, once the diagnosis named this effect (its candidate
        record `row`): the parameters to change and why; None: the run stays as it is."""
        with self._user_code("experiment_changes_fn"):
            out = self.experiment_changes_of(procedure, row)
        if out is None:
            return None
        if not (isinstance(out, tuple) and len(out) == 2 and isinstance(out[0], dict)):
            raise self._returns_error("experiment_changes_fn", "a tuple (parameters dict, why), or None", out)
        return {str(k): _set_value(v) for k, v in out[0].items()}, str(out[1])

    def cautions(self, params, row: dict, named: list[str]) -> list[str]:
        """Lines the user should read before relying on a refit with the effect, given the params the
        diagnosis used, the effect's candidate record `row` and the effects it named."""
        with self._user_code("cautions_fn"):
            out = self.cautions_of(params, row, named)
        if not isinstance(out, list | tuple) or not all(isinstance(c, str) for c in out):
            raise self._returns_error("cautions_fn", "a list of lines (str)", out)
        return list(out)

    def refit_step(self, params, logs: Sequence[RecordedLog]) -> RefitStep | None:
        """After the joint refit: a fit of the effect's own on the dynamic `logs` of the refit (where
        the block fit cannot resolve its term), given the refitted EpsParams; None: nothing to add."""
        with self._user_code("refit_step_fn"):
            out = self.refit_step_of(params, logs)
        if out is not None and not isinstance(out, RefitStep):
            raise self._returns_error("refit_step_fn", "an estimator.effects.RefitStep, or None", out)
        return out

    def _returns_error(self, fn: str, expected: str, got) -> EpsrigError:
        where = "built-in effect" if self.source == "built-in" else f"effect file {self.source}"
        return EpsrigError(f"{where}: {self.name}.{fn} must return {expected} (got {type(got).__name__})")

    def describe(self) -> dict:
        return {
            "name": self.name, "summary": self.summary, "doc": self.doc, "equation": self.equation,
            "uses": list(self.uses), "source": self.source,
            "params": [{"name": p.name, "unit": p.unit, "init": p.init, "typical": p.typical,
                        "linear": p.linear, "fixed": p.fixed, "doc": p.doc} for p in self.params],
        }
