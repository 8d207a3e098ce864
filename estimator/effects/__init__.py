"""Effect library: named physical terms that extend the baseline friction/plant model.

    from estimator.effects import library, get_effect, effect_terms, apply_effect_params
    lib = library(["my_effect.py"])           # built-ins plus user-defined effects
    eff = lib["stribeck"]; eff.describe()
    T_extra = effect_terms(params, signals)   # per-sample torque for estimate_log_arrays(T_extra=)
    params2 = apply_effect_params(params)     # parameter changes (inertia_error -> J_1m)

The interface (`Effect`, `Param`, and what diagnose and the refit read of an effect: `Experiment`,
`RefitStep`, the seams `ExcitationData` and `RecordedLog`) is in `core.py`, the built-ins in
`builtin.py` (backlash, with its tie-rod fit, in `backlash.py`), the loader of user effect files in
`loader.py`, the terms over a whole log in `offline.py` and the online path of a run in `online.py`.
Writing an effect: docs/how-to/add-an-effect.md.
"""

from .builtin import ADVISED, BUILTIN
from .core import Effect, ExcitationData, Experiment, Param, RecordedLog, RefitStep, excitation_record
from .derived import derive
from .loader import entries_of, get_effect, library, load_effect_file
from .offline import apply_effect_params, corrected_signals, effect_terms, estimate_with_effects, model_terms
from .online import EffectEstimator, OnlineEffects
from .signals import EFFECT_INPUTS, TickSignals, effect_signals, log_effect_signals, tick_signals

__all__ = ["Effect", "Param", "derive", "library", "get_effect", "load_effect_file", "entries_of",
           "effect_terms", "apply_effect_params", "OnlineEffects", "EffectEstimator", "estimate_with_effects",
           "corrected_signals", "model_terms", "EFFECT_INPUTS", "TickSignals", "effect_signals", "log_effect_signals",
           "tick_signals", "BUILTIN", "ADVISED", "Experiment", "RefitStep", "ExcitationData", "RecordedLog",
           "excitation_record"]
