"""The safety layer: the only path from a control law to `rig.send`.

Every tick the engine hands the layer the latest `Reading` and the control law's `Demand`. The layer

1. checks the *inputs*: e-stop, new fault messages of the drivers, ECU fault bits, drive states,
   the age of every input stream (watchdogs; the drives' heartbeats are streams too), measured rack
   position against the soft limits, measured rack force and steering-wheel speed against their limits,
   and the force tracking of the linear motor (F_r ~ -F_lm in force mode: a runaway is a fault);
2. checks the *demand*: non-finite values are a fault (a broken control law), then every actuator
   command is clamped to its configured limit and slew-rate limited against the previous command.

A violated input limit, a stale stream or a broken law latches a `Fault`: from then on the layer only
lets the safe command through (override released, linear-motor force ramped down at its slew limit,
steering robot stopped), and the engine starts the rig's safe-state sequence in the same tick.
Clamping (saturating) an actuator command is not a fault: it is counted per channel and the first
clamp per channel is reported so that the engine can log a `limit` event.

The layer works on plain data (`Demand`, an object with the `Reading` attributes), so it is unit-
and property-tested without a rig. Its limits are the rig config's validated `[limits]`
(`rig.config.Limits`, every key required) and the stream ages of `[watchdogs]`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

# the modes of a `Demand` are the rig Command's: LM_OFF (drive disabled, no force), LM_FORCE (cyclic
# force mode, F_lm is the set-point); ROBOT_FREE (released, wheel free), ROBOT_VELOCITY (velocity
# loop on omega_sw). STREAMS: the input streams with watchdogs, each present in `Reading.age`.
from rig.command import LM_FORCE, LM_OFF, ROBOT_FREE, ROBOT_VELOCITY, STREAMS, Command, Reading  # noqa: F401
from rig.config import Limits

#: What a control law asks the actuators for in one tick (SI units): the rig's `Command` (override
#: torque, linear-motor mode and force, steering-robot mode and speed), before the layer's `filter`.
Demand = Command


@dataclass
class Fault:
    """A latched fault: `kind` is a short machine name, `detail` one line for the user."""

    t: float
    kind: str
    detail: str
    params: dict = field(default_factory=dict)


class SafetyLayer:
    """Checks inputs, clamps and slew-limits commands; latches the first fault.

    `filter(rd, demand)` returns the command to send (a new `Demand`); `fault` is set (and stays set)
    after any violation. `clamped` counts clamped ticks per channel, `new_clamps` lists the channels
    clamped for the first time in the last call (for `limit` events).
    """

    CHANNELS = ("T_override", "F_lm", "omega_sw")

    def __init__(self, limits: Limits, watchdog: Mapping[str, float], dt: float):
        missing = [s for s in STREAMS if s not in watchdog]
        if missing:
            raise ValueError(f"safety layer: no watchdog for stream {missing[0]}")
        self.lim = limits
        self.watchdog = dict(watchdog)  # stream -> max age (s)
        self.dt = float(dt)
        self.fault: Fault | None = None
        self.prev = Demand()
        self.clamped = dict.fromkeys(self.CHANNELS, 0)
        self.new_clamps: list[str] = []
        self.armed_watchdogs = True
        self._track = 0
        self._state_norm: dict[str, str] = {}  # drive state text -> normalised (per-tick cache)

    # ---- inputs --------------------------------------------------------------------------------
    def check_inputs(self, rd: Reading) -> Fault | None:
        """The first violated input condition of this reading, or None."""
        t = float(rd.t)
        if rd.estop:
            return Fault(t, "estop", "emergency stop pressed")
        msgs = rd.faults
        if msgs:
            m = msgs[0]
            return Fault(t, m.kind or "rig_fault", m.detail or str(m), {"device": m.source} if m.source else {})
        bits = rd.ecu_fault_bits or 0
        if bits:
            return Fault(t, "ecu_fault", f"EPS ECU reports fault bits 0x{int(bits):X}")
        norm = self._state_norm
        for name, state in rd.drive_state.items():
            s = norm.get(state) if type(state) is str else None
            if s is None:
                s = str(getattr(state, "name", state)).upper().replace(" ", "_")
                if type(state) is str and len(norm) < 64:  # the drives' few state names
                    norm[state] = s
            if "FAULT" in s and "NO_FAULT" not in s:
                return Fault(t, "drive_fault", f"drive {name} is in state {s}", {"drive": name})
        if self.armed_watchdogs:
            age = rd.age
            for stream, timeout in self.watchdog.items():
                a = age.get(stream, math.inf)
                if not a <= timeout:  # also NaN / inf: never received
                    return Fault(t, "watchdog", f"no data from {stream} for {a * 1e3:.1f} ms "
                                 f"(watchdog {timeout * 1e3:.0f} ms)", {"stream": stream, "age": a})
        x_r = float(rd.x_r)
        if abs(x_r) > self.lim.x_r_soft:
            return Fault(t, "x_r_limit", f"rack position x_r = {x_r * 1e3:.1f} mm beyond the soft limit "
                         f"+-{self.lim.x_r_soft * 1e3:.1f} mm", {"x_r": x_r})
        F_r = float(rd.F_r)
        if abs(F_r) > self.lim.F_r_max:
            return Fault(t, "F_r_limit", f"rack force F_r = {F_r:.0f} N beyond the limit "
                         f"+-{self.lim.F_r_max:.0f} N", {"F_r": F_r})
        w = float(rd.omega_sw)
        if abs(w) > self.lim.omega_sw_trip:
            return Fault(t, "omega_sw_limit", f"steering-wheel speed omega_sw = {w:.2f} rad/s beyond "
                         f"+-{self.lim.omega_sw_trip:.2f} rad/s", {"omega_sw": w})
        # force tracking of the linear motor: the load cell sits between LM and tie rod, so in force
        # mode F_r ~ -F_lm (eq. 1d sign); a large lasting deviation is a runaway or a broken force loop
        p = self.prev
        if p.lm_mode == LM_FORCE and math.isfinite(F_r):
            dev = F_r + p.F_lm
            self._track = self._track + 1 if abs(dev) > self.lim.F_lm_track_max else 0
            if self._track >= self.lim.track_ticks:
                return Fault(t, "lm_tracking", f"rack force F_r = {F_r:.0f} N does not follow the linear-motor "
                             f"command {-p.F_lm:.0f} N (deviation beyond {self.lim.F_lm_track_max:.0f} N)",
                             {"F_r": F_r, "F_lm": p.F_lm})
        else:
            self._track = 0
        return None

    # ---- commands ------------------------------------------------------------------------------
    def _limit(self, name: str, want: float, prev: float, vmax: float, rate: float) -> float:
        v = min(max(want, -vmax), vmax)
        step = rate * self.dt
        v = min(max(v, prev - step), prev + step)
        if v != want:
            if self.clamped[name] == 0:
                self.new_clamps.append(name)
            self.clamped[name] += 1
        return v

    def safe_command(self) -> Demand:
        """The command held after a fault: override released, LM force ramped down at its slew
        limit, steering robot stopped (velocity 0 at its slew limit, then released)."""
        p = self.prev
        step_F = self.lim.dF_lm_max * self.dt
        F = 0.0 if abs(p.F_lm) <= step_F else p.F_lm - math.copysign(step_F, p.F_lm)
        step_w = self.lim.domega_sw_max * self.dt
        w = 0.0 if abs(p.omega_sw) <= step_w else p.omega_sw - math.copysign(step_w, p.omega_sw)
        robot = ROBOT_VELOCITY if (p.robot_mode == ROBOT_VELOCITY and w != 0.0) else ROBOT_FREE
        lm = LM_FORCE if F != 0.0 else LM_OFF
        out = Demand(False, 0.0, lm, F, robot, w if robot == ROBOT_VELOCITY else 0.0)
        self.prev = out
        return out

    def filter(self, rd: Reading, want: Demand) -> Demand:
        """One tick: the command that may be sent for `want` given reading `rd`."""
        if self.new_clamps:
            self.new_clamps = []
        if self.fault is None:
            self.fault = self.check_inputs(rd)
        isfinite = math.isfinite
        if self.fault is None and not (isfinite(want.T_override) and isfinite(want.F_lm)
                                       and isfinite(want.omega_sw)):
            bad = [n for n in self.CHANNELS if not isfinite(float(getattr(want, n)))]
            self.fault = Fault(float(rd.t), "control_law", f"control law demanded a non-finite "
                               f"{bad[0]} ({getattr(want, bad[0])})")
        if self.fault is not None:
            return self.safe_command()
        p, lim, dt = self.prev, self.lim, self.dt
        en = bool(want.override_enable)
        T = float(want.T_override) if en else 0.0
        pT = p.T_override if p.override_enable else 0.0
        vmax, step = lim.T_override_max, lim.dT_override_max * dt
        # within the limit and the slew rate: what _limit returns, without the call
        if not (-vmax <= T <= vmax and pT - step <= T <= pT + step):
            T = self._limit("T_override", T, pT, vmax, lim.dT_override_max)
        lm = LM_FORCE if want.lm_mode == LM_FORCE else LM_OFF
        F = float(want.F_lm) if lm == LM_FORCE else 0.0
        pF, vmax, step = p.F_lm, lim.F_lm_max, lim.dF_lm_max * dt
        if not (-vmax <= F <= vmax and pF - step <= F <= pF + step):
            F = self._limit("F_lm", F, pF, vmax, lim.dF_lm_max)
        if lm == LM_OFF and F != 0.0:
            lm = LM_FORCE  # switching off: keep force mode while the force ramps down
        robot = ROBOT_VELOCITY if want.robot_mode == ROBOT_VELOCITY else ROBOT_FREE
        w = float(want.omega_sw) if robot == ROBOT_VELOCITY else 0.0
        pw, vmax, step = p.omega_sw, lim.omega_sw_max, lim.domega_sw_max * dt
        if not (-vmax <= w <= vmax and pw - step <= w <= pw + step):
            w = self._limit("omega_sw", w, pw, vmax, lim.domega_sw_max)
        if robot == ROBOT_FREE and w != 0.0:
            robot = ROBOT_VELOCITY  # releasing: brake the wheel speed down first
        out = Demand(en, T, lm, F, robot, w)
        self.prev = out
        return out

    def within_limits(self, cmd: Demand, prev: Demand) -> bool:
        """True when `cmd` respects every command limit and slew rate relative to `prev`
        (used by tests and as a last assertion before the bus)."""
        lim, eps = self.lim, 1e-9
        pT = prev.T_override if prev.override_enable else 0.0
        T = cmd.T_override if cmd.override_enable else 0.0
        ok = abs(T) <= lim.T_override_max + eps and abs(cmd.F_lm) <= lim.F_lm_max + eps
        ok &= abs(cmd.omega_sw) <= lim.omega_sw_max + eps
        if cmd.override_enable:
            ok &= abs(T - pT) <= lim.dT_override_max * self.dt * (1 + 1e-9) + eps
        ok &= abs(cmd.F_lm - prev.F_lm) <= lim.dF_lm_max * self.dt * (1 + 1e-9) + eps
        ok &= abs(cmd.omega_sw - prev.omega_sw) <= lim.domega_sw_max * self.dt * (1 + 1e-9) + eps
        return bool(ok)
