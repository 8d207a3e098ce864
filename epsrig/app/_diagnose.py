"""Diagnose: which physical effect the model misses (`identification.diagnose`), with the advice on
what the logs cannot tell and the runs that would (`identification.experiment_design`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from epsrig import console
from identification import experiment_design
from identification.diagnose import diagnose as diagnose_logs
from identification.diagnose import write_report
from identification.diagnosis import Diagnosis
from identification.effect_data import LogData, prepare_log
from identification.pooling import check_pool, recording_rig

from ._params import ParamsFile, as_params_file

Say = Callable[[str], None]


@dataclass
class DiagnoseResult:
    """One `diagnose`: the `diagnosis` (verdict, named effects, candidates, signals), the `advice`
    (ambiguous groups, unexcited effects, lash test, torque gain, next experiments), the logs
    screened out of the pool and the rig the suggested runs name, with where that name came from
    (`rig_from`: "option", "logs" (the rig that recorded them) or "default" (the logs do not say,
    as imported ones: the lab rig))."""

    diagnosis: Diagnosis
    advice: dict
    left_out: list[str] = field(default_factory=list)
    rig: str = "lab"
    rig_from: str = "default"
    report: Path | None = None

    @property
    def verdict(self) -> str:
        return self.diagnosis.verdict

    @property
    def named(self) -> list[str]:
        """The effects the logs name, in order: the forward selection's and a significant lash test."""
        return experiment_design.named(self.diagnosis, self.advice)

    def to_json(self) -> dict:
        doc = {**self.diagnosis.to_json(), "left_out": self.left_out, **self.advice}
        if self.report is not None:
            doc["report"] = str(self.report)
        return doc

    def lines(self) -> list[str]:
        """The text `epsrig diagnose` prints."""
        out = self.diagnosis.lines() + experiment_design.text_lines(self.advice)
        if self.rig_from == "default" and self.advice.get("next_experiments"):
            out.append("note: these logs do not say which rig recorded them: the suggested runs name the lab rig "
                       "(`--rig lab`, config rig.lab.toml); --rig names another")
        return out

    def __repr__(self) -> str:
        return "\n".join([repr(self.diagnosis)] + self.lines()[2:])

    def _repr_html_(self) -> str:
        return self.diagnosis._repr_html_()


def diagnose(logs: Sequence[str], params, *, effect_files: Sequence[str] = (), rig: str | None = None,
             ecu_delay: float | None = None, force: bool = False, report: str | Path | None = None,
             progress=None, say: Say = console.say) -> DiagnoseResult:
    """`epsrig diagnose LOG... --params P`: the logs of one unit pooled (`force`: warn instead of stop
    on another unit), each candidate effect (built-in and of `effect_files`) tested on held-out data;
    `rig` names the rig of the suggested runs (default: the rig that recorded the logs, else "lab");
    `progress(what)` is called before each candidate model is cross-validated."""
    pf: ParamsFile = as_params_file(params)
    paths, left_out, facts = check_pool(list(logs), "diagnose", force, say)  # one unit, no faulted run
    data = [prepare_log(p, pf.params, ecu_delay=ecu_delay) for p in paths]
    recorded = recording_rig([f.metadata for f in facts])
    res = diagnose_data(data, pf.params, effect_files=effect_files, rig=rig or recorded or "lab", progress=progress)
    res.left_out = left_out
    res.rig_from = "option" if rig else "logs" if recorded else "default"
    if report:
        res.report = write_report(res.diagnosis, data, report)
        say(f"report: {res.report}")
    return res


def diagnose_data(data: Sequence[LogData], params, *, effect_files: Sequence[str] = (), rig: str = "sim",
                  quick: bool = False, candidates: Sequence[str] | None = None, progress=None) -> DiagnoseResult:
    """The diagnosis and its advice on logs already prepared (`identification.effect_data.prepare_log`),
    as the studies and `investigate` run it: `rig` names the rig of the suggested runs, `quick` asks
    for their short settings, `candidates` restricts the effects tried (default: every one)."""
    pf = as_params_file(params)
    files = list(effect_files)
    d = diagnose_logs(list(data), pf.params, effect_files=files, progress=progress,
                      candidates=list(candidates) if candidates is not None else None)
    advice = experiment_design.advise(d, list(data), pf.params, effect_files=files, rig=rig, quick=quick)
    return DiagnoseResult(d, advice, rig=rig, rig_from="option")
