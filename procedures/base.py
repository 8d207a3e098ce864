"""What a procedure is: validated parameters plus a plan of steps (a Bluesky-like split).

A `Procedure` subclass declares

* `Params`: a pydantic `Section` whose defaults are the paper's values; the file
  `config/procedures/<name>.toml` and `--set key=value` overrides are validated against it;
* `plan(p, ctx)`: the list of `Step`s. Each step has a name, a `phase` (the logged step phase: "ramp",
  "settle", "measure", "return", ...), a duration in seconds (the maximum when the step ends on a
  condition), the parameters that go into its `step` event, and a control law: a callable that
  fills the tick's `Demand` from the `Tick` (reading, estimator output, step time);
* `check(p, limits, mech)`: problems of the parameters against the rig limits (for `--dry-run`
  and before a run touches the bus);
* `results(state)`: values the procedure found (e.g. adapted k0+/k0-), logged as a `result` event.

The engine (`procedures/engine.py`) runs the plan; a procedure never talks to the rig itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

from epsrig.config import Section
from epsrig.errors import EpsrigError
from estimator.params import Mechanics
from rig.command import Reading
from rig.config import Limits

from .safety import Demand


class ProcedureFault(EpsrigError):
    """Raised by a control law whose own loop fails (a speed loop that oscillates): the engine ends
    the run in the safe state with a `procedure` fault carrying the message, which should say which
    parameter to change."""


class ProcedureParams(Section):
    """Parameters every procedure has."""

    seed: int = 0  # seed of the simulated rig (sensor noise, plant variation); ignored on hardware


@dataclass
class Tick:
    """What a control law sees in one tick; `cmd` is the demand it fills (carried over from the
    previous tick, so a law sets only what it controls); `state` is the step's scratch dict and
    `shared` the procedure's (persists across steps)."""

    t: float = 0.0  # s, run time
    t_step: float = 0.0  # s, time since the step started
    rd: Reading | None = None  # the rig's reading of this tick
    F_r_hat: float = math.nan  # N, online estimate
    T_f_hat: float = math.nan  # Nm, online estimate
    cmd: Demand = field(default_factory=Demand)
    state: dict = field(default_factory=dict)
    shared: dict = field(default_factory=dict)
    mech: Mechanics = field(default_factory=Mechanics)
    dt: float = 1e-3


Law = Callable[[Tick], None]


@dataclass
class Step:
    """One step of a plan. `until(tick) -> bool` ends the step early (duration is then the maximum);
    `on_end(tick) -> dict | None` may return values that are logged as a `step_end` event."""

    name: str
    phase: str
    duration: float
    law: Law
    params: dict = field(default_factory=dict)
    until: Callable[[Tick], bool] | None = None
    on_end: Callable[[Tick], dict | None] | None = None
    expected: float | None = None  # s, typical duration of a step that ends on a condition


class Procedure:
    """Base class; subclasses set `name`, `title`, `Params` and implement `plan`."""

    name: ClassVar[str] = ""
    title: ClassVar[str] = ""
    paper: ClassVar[str] = ""  # where in the paper the procedure comes from
    Params: ClassVar[type[ProcedureParams]] = ProcedureParams

    def plan(self, p: Any, mech: Mechanics) -> list[Step]:
        raise NotImplementedError

    def check(self, p: Any, limits: Limits, mech: Mechanics) -> list[str]:
        """Problems of the parameters against the rig limits (one line each)."""
        return []

    def results(self, shared: dict) -> dict:
        """Values found by the procedure (logged as a `result` event and returned)."""
        return {}


# ---------------------------------------------------------------------------------------------------
# Signal shapes and control-law building blocks (pure functions, unit-tested with plain data)

def chirp_phase(t: float, f0: float, f1: float, T: float) -> float:
    """Phase (rad) of a linear sine sweep from f0 to f1 (Hz) over T seconds (held at f1 after T)."""
    if t <= T:
        return 2.0 * math.pi * (f0 * t + 0.5 * (f1 - f0) * t * t / T)
    return 2.0 * math.pi * (f0 * T + 0.5 * (f1 - f0) * T + f1 * (t - T))


def fade(t: float, T: float, t_in: float) -> float:
    """Amplitude envelope 0..1: raised-cosine fade-in over t_in at the start and fade-out at the end."""
    if t_in <= 0:
        return 1.0 if 0 <= t <= T else 0.0
    if t < 0 or t > T:
        return 0.0
    a = min(t / t_in, (T - t) / t_in, 1.0)
    return 0.5 - 0.5 * math.cos(math.pi * a)


def smooth_ramp(t: float, T: float, a: float, b: float) -> float:
    """From a to b over T seconds with a raised-cosine profile (continuous slope 0 at both ends)."""
    if T <= 0 or t >= T:
        return b
    if t <= 0:
        return a
    return a + (b - a) * (0.5 - 0.5 * math.cos(math.pi * t / T))


def spring_damper_force(x_r: float, v_r: float, k: float, d: float, x0: float = 0.0) -> float:
    """Rack force of a linear spring-damper (N, acting on the rack): F = -(k (x_r - x0) + d v_r)."""
    if not (math.isfinite(x_r) and math.isfinite(v_r)):
        return 0.0
    return -(k * (x_r - x0) + d * v_r)


def rack_speed(rd: Any, mech: Mechanics) -> float:
    """Rack speed (m/s) from the rotor speed: v_r = omega_rot / i_APA (phi_rot = i_APA x_r)."""
    w = float(rd.omega_rot)
    return w / mech.i_APA if math.isfinite(w) else 0.0


def finite(v: float, default: float = 0.0) -> float:
    v = float(v)
    return v if math.isfinite(v) else default
