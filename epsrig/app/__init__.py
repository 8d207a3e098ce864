"""The application layer: the use cases of epsrig as Python functions with typed results, under the
command line and above `procedures` and `identification` (docs/how-to/python-api.md).

Each call returns a dataclass whose `to_json()` is the document the matching `--json` command prints
and whose `repr` is its text output; params files are `ParamsFile`s, the validated model with the
file's own table beside it (what a written file starts from).

The names are loaded on first use (PEP 562): a command module imports `epsrig.app` at its top, and
`epsrig --help` still starts without numpy, scipy or the simulated rig.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: public name -> the private module that defines it
_HOME = {
    "EffectsRefit": "_effects", "refit_with": "_effects",
    "FrfFit": "_frf", "fit_frf": "_frf",
    "FrictionFit": "_friction", "check_effects": "_friction", "collect_windows": "_friction",
    "fit_friction": "_friction", "fit_friction_logs": "_friction", "friction_lines": "_friction",
    "LugreResult": "_lugre", "fit_lugre": "_lugre", "fit_lugre_logs": "_lugre", "lugre_logs_among": "_lugre",
    "refit_with_effects": "_lugre", "rig_estimator_settings": "_lugre",
    "ParamsFile": "_params", "as_params_file": "_params", "load_params_file": "_params", "write_params": "_params",
    "PerLogFit": "_per_log", "fit_friction_per_log": "_per_log",
    "Comparison": "_compare", "compare": "_compare",
    "Estimate": "_estimate", "estimate": "_estimate", "estimate_logs": "_estimate",
    "Export": "_logs", "ImportResult": "_logs", "LogSummary": "_logs", "describe_log": "_logs",
    "export_logs": "_logs", "import_log": "_logs", "read_signals": "_logs",
    "LabFolder": "_lab", "init_lab": "_lab",
    "effect_file_text": "_effect_files", "effect_library": "_effect_files", "effect_lines": "_effect_files",
    "new_effect_file": "_effect_files",
    "describe_procedures": "_procedures",
    "per_log_outputs": "_outputs",
    "DiagnoseResult": "_diagnose", "diagnose": "_diagnose", "diagnose_data": "_diagnose",
    "Investigation": "_investigate", "investigate": "_investigate",
    "RunPlan": "_run", "plan": "_run", "run": "_run",
    "CheckResult": "_check", "check": "_check",
    "DemoSetup": "_demo", "demo_setup": "_demo",
}

__all__ = sorted(_HOME)


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module 'epsrig.app' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value  # later look-ups are plain attribute reads
    return value


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:  # what type checkers and editors see: the same names, imported eagerly
    from ._check import CheckResult, check
    from ._compare import Comparison, compare
    from ._demo import DemoSetup, demo_setup
    from ._diagnose import DiagnoseResult, diagnose, diagnose_data
    from ._effect_files import effect_file_text, effect_library, effect_lines, new_effect_file
    from ._effects import EffectsRefit, refit_with
    from ._estimate import Estimate, estimate, estimate_logs
    from ._frf import FrfFit, fit_frf
    from ._friction import (
        FrictionFit,
        check_effects,
        collect_windows,
        fit_friction,
        fit_friction_logs,
        friction_lines,
    )
    from ._investigate import Investigation, investigate
    from ._lab import LabFolder, init_lab
    from ._logs import Export, ImportResult, LogSummary, describe_log, export_logs, import_log, read_signals
    from ._lugre import (
        LugreResult,
        fit_lugre,
        fit_lugre_logs,
        lugre_logs_among,
        refit_with_effects,
        rig_estimator_settings,
    )
    from ._outputs import per_log_outputs
    from ._params import ParamsFile, as_params_file, load_params_file, write_params
    from ._per_log import PerLogFit, fit_friction_per_log
    from ._procedures import describe_procedures
    from ._run import RunPlan, plan, run
