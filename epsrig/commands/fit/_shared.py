"""What the `epsrig fit` sub-commands share: the LOG/--params/--out/--report/--json options,
--force, and how a result is shown."""

from __future__ import annotations

from epsrig.console import emit_json, say


def add_force(p) -> None:
    p.add_argument("--force", action="store_true",
                   help="pool logs that the checks say come from different units (metadata, or for friction "
                   "a per-log eq. (3) fit outside the others' intervals): warn instead of stop; faulted and "
                   "unsuitable logs are left out all the same")


def add_common(p, params_required: bool = False) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="MCAP log(s); several logs of one unit are pooled")
    p.add_argument("--params", required=params_required, metavar="PARAMS",
                   help="EPS params file to start from " + (
                       "(required: the static friction comes from it, e.g. from `epsrig fit friction`)"
                       if params_required else "(default: eps.toml of the config, the paper's values)"))
    p.add_argument("--out", metavar="PARAMS", help="write the fitted params file here")
    p.add_argument("--report", metavar="DIR", help="write PNG plots and report.html here")
    p.add_argument("--json", action="store_true", help="the result as one JSON document on stdout")


def show(res, as_json: bool) -> int:
    """The result as the one JSON document on stdout, or its text on stderr."""
    if as_json:
        emit_json(res.to_json())
    else:
        for line in res.lines():
            say(line)
    return 0
