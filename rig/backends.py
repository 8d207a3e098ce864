"""Which rig a config opens: the backend table, the rig config's loader and `open_rig`.

    from rig.backends import load_rig, open_rig
    rig = open_rig(load_rig("sim"), seed=0, faults=["ecu_silent@3.0"])

`BACKENDS` names each backend's opener by module and attribute, as python-can's interface table
does: the module is imported only when a rig of that kind opens, so the drivers never import the
simulated rig (`rig.sim`) and a lab installation never loads the simulation's plant kernels. The
simulated rig's config model (`rig.sim.config.SimRigConfig`) and its fault specs are data this
module reads itself; nothing else outside `rig.sim` imports `rig.sim` (import-linter contract).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Protocol

from epsrig.config import apply_overrides, read_toml, resolve, validate
from epsrig.errors import EpsrigError
from rig.clock import MonotonicClock, VirtualClock
from rig.config import RigConfig
from rig.control import TickClock
from rig.sim.config import SimRigConfig
from rig.sim.faults import FaultSpec, parse_fault

__all__ = ["BACKENDS", "FaultSpec", "backend_name", "load_rig", "open_rig", "parse_fault", "signal_level"]

#: backend name -> (module, opener); an opener is a `RigOpener`
BACKENDS: dict[str, tuple[str, str]] = {
    "lab": ("rig.rig", "open_lab_rig"),
    "sim": ("rig.sim.backend", "open_sim_rig"),
    "sim-direct": ("rig.sim.direct", "open_direct_rig"),
}


class RigOpener(Protocol):
    """Opens the rig of `cfg` on `clock`; the simulated world's options are ignored where they do
    not apply. The result is what the procedure engine drives (`procedures.ports.EngineRig`)."""

    def __call__(self, cfg: RigConfig, clock: TickClock, *, seed: int, faults: list[FaultSpec], sim_bus: str,
                 loadcell_link: str) -> Any: ...


def load_rig(name_or_path: str | Path = "sim", overrides: list[str] | None = None) -> RigConfig:
    """``"sim"``, ``"sim-direct"``, ``"lab"`` (config/rig.<name>.toml) or a path -> the validated config
    of the rig its ``kind`` names: :class:`SimRigConfig` (with the [sim] physics) or :class:`RigConfig`
    (lab). A top-level ``extends = "sim"`` reads that config first and puts this file's keys over it.

    ``overrides`` are ``dotted.key=value`` strings (``--set rig.limits.x_r_soft=60mm`` arrives
    here as ``limits.x_r_soft=60mm``)."""
    path = resolve(name_or_path)
    data = read_toml(path)
    base = data.pop("extends", None)  # a config of its own on top of another one (e.g. sim-direct on sim)
    if base is not None:
        data = _merged(read_toml(resolve(base)), data)
    data = apply_overrides(data, overrides)
    data.setdefault("name", Path(path).stem)
    model = SimRigConfig if data.get("kind", "sim") == "sim" else RigConfig
    return validate(data, model, str(path) + (" (with --set)" if overrides else ""), overrides, "rig.")


def _merged(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def signal_level(cfg: RigConfig) -> bool:
    """The config is of the signal-level simulated rig (no buses, no serial port: `rig.sim.direct`)."""
    return isinstance(cfg, SimRigConfig) and cfg.transport == "direct"


def backend_name(cfg: RigConfig) -> str:
    """The `BACKENDS` entry of a config: its ``kind``, and for a simulated rig its ``transport``."""
    if cfg.kind != "sim":
        return "lab"
    return "sim-direct" if signal_level(cfg) else "sim"


def open_rig(cfg: RigConfig, seed: int = 0, faults=None, realtime: bool = False,
             sim_bus: str = "lockstep", loadcell_link: str | None = None):
    """The rig of config `cfg` on its backend (`BACKENDS`): the simulated world (kind 'sim'), its
    signal-level variant (``transport = "direct"``, `rig.sim.direct.DirectRig`) or the lab hardware.

    faults: [("ecu_silent", 3.0), ...] or ["ecu_silent@3.0", ...] (simulated rig only).
    realtime: pace the ticks with the monotonic clock (always on for kind 'lab').
    sim_bus: 'lockstep' (fast in-process bus, default) or 'python-can' (python-can VirtualBus,
        slower; start-up then uses the background pump thread like hardware).
    loadcell_link: the simulated load cell's serial line, 'url' (pyserial URL of an in-memory line,
        the default) or 'pty' (a pseudo-terminal): the same bytes either way. A realtime run on the
        pty waits for the kernel's tty worker, a normal-priority thread that a busy machine starves
        for milliseconds (late ticks, or a stale load cell): that measures the host, not the rig."""
    if not isinstance(cfg, RigConfig):
        raise EpsrigError("open_rig: cfg must be a RigConfig (use rig.backends.load_rig)")
    specs = [parse_fault(f) for f in faults or []]
    sim = cfg.kind == "sim"
    if sim and not isinstance(cfg, SimRigConfig):
        raise EpsrigError("open_rig: a simulated rig needs its [sim] physics (use rig.backends.load_rig)")
    if specs and not sim:
        raise EpsrigError("--fault: fault injection exists only on the simulated rig (kind = 'sim')")
    clock = MonotonicClock(cfg.fs) if (realtime or not sim) else VirtualClock(cfg.fs)
    module, attr = BACKENDS[backend_name(cfg)]
    opener: RigOpener = getattr(importlib.import_module(module), attr)
    return opener(cfg, clock, seed=seed, faults=specs, sim_bus=sim_bus, loadcell_link=loadcell_link or "url")
