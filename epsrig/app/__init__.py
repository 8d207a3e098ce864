"""The application layer: the use cases of epsrig as Python functions with typed results, under the
command line and above `procedures` and `identification` (docs/how-to/python-api.md).

Each fit returns a dataclass whose `to_json()` is the document the matching `--json` command prints
and whose `repr` is its text output; params files are `ParamsFile`s, the validated model with the
file's own table beside it (what a written file starts from).
"""

from ._effects import EffectsRefit, refit_with
from ._frf import FrfFit, fit_frf
from ._friction import (
    FrictionFit,
    check_effects,
    collect_windows,
    fit_friction,
    fit_friction_logs,
    friction_lines,
)
from ._lugre import (
    LugreResult,
    fit_lugre,
    fit_lugre_logs,
    lugre_logs_among,
    refit_with_effects,
    rig_estimator_settings,
)
from ._params import ParamsFile, as_params_file, load_params_file, write_params
from ._per_log import PerLogFit, fit_friction_per_log

__all__ = [
    "EffectsRefit", "FrfFit", "FrictionFit", "LugreResult", "ParamsFile", "PerLogFit",
    "as_params_file", "check_effects", "collect_windows", "fit_frf", "fit_friction", "fit_friction_logs",
    "fit_friction_per_log", "fit_lugre", "fit_lugre_logs", "friction_lines", "load_params_file",
    "lugre_logs_among", "refit_with", "refit_with_effects", "rig_estimator_settings", "write_params",
]
