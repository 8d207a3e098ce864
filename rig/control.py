"""What the rig does with its device clients every tick, whatever carries their frames: the latest
`Command` applied to them, the safe-state sequence and the `Reading`.

Two rigs compose one `RigControl`: `rig.rig.Rig` (the drivers on CAN buses and a serial line) and
`rig.sim.direct.DirectRig` (the same kind of clients on the signal-level simulated devices). They
differ only in how one tick carries the clients' output to the devices and their values back (the
`cycle` each passes in), so the command, the safe state and the reading are the same code on both.

The clients are seen through the Protocols below: the attributes and methods of `rig.ecu.EcuClient`,
`rig.cia402.Cia402Drive` and `rig.loadcell.LoadcellClient` that the control reads and commands.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Protocol

from epsrig.errors import EpsrigError
from rig.cia402_states import CST, PP, PV
from rig.clock import MonotonicClock
from rig.command import LM_FORCE, LM_POSITION, NAN, ROBOT_POSITION, ROBOT_VELOCITY, Command, Reading
from rig.config import DriveConfig, RigConfig
from rig.ecu import RigFault

log = logging.getLogger("rig")

#: wait_until(predicate, timeout_s, what): ticks until predicate() holds, or EpsrigError(what)
WaitUntil = Callable[[Callable[[], bool], float, str], None]


class TickClock(Protocol):
    realtime: bool

    def now(self) -> float: ...

    def tick(self) -> float: ...


class EcuPort(Protocol):
    """The ECU client: decoded sensor values, override state, the override command."""

    T_sen: float
    T_em: float
    omega_rot: float
    phi_rot: float
    temp: float
    t_status: float
    override_state: int
    fault_bits: int

    @property
    def t_sensors(self) -> float: ...

    def set_override(self, enable: bool, T: float) -> None: ...

    def transmit(self, t: float) -> None: ...


class DrivePort(Protocol):
    """A CiA 402 drive client: actual values in SI, state, the set-point of the next tick."""

    cfg: DriveConfig
    position: float
    velocity: float
    torque: float
    t_heartbeat: float

    @property
    def state(self) -> str: ...

    @property
    def interlock(self) -> bool: ...

    @property
    def t_update(self) -> float: ...

    def configure(self, wait_until: WaitUntil) -> None: ...

    def command(self, enabled: bool, mode: int, target: float, position: float | None = None) -> None: ...

    def quick_stop(self, on: bool = True) -> None: ...

    def transmit(self, t: float) -> None: ...

    def check_heartbeat(self, t: float, timeout: float) -> None: ...


class LoadcellPort(Protocol):
    """The load-cell client: the latest rack force and when it came."""

    F_r: float
    t_update: float

    def start(self, wait_until: WaitUntil) -> None: ...

    def poll(self, t: float) -> int: ...


class RigControl:
    """The command, safe-state latch and reading of one rig's clients (module docstring).

    `stats` is the rig's counter dict (``send_ignored`` is counted here)."""

    def __init__(self, cfg: RigConfig, clock: TickClock, ecu: EcuPort, lm: DrivePort, robot: DrivePort,
                 loadcell: LoadcellPort, faults: list[RigFault], stats: dict[str, int]):
        self.cfg = cfg
        self.dt = 1.0 / float(cfg.fs)
        self.clock = clock
        self.ecu, self.lm, self.robot, self.loadcell = ecu, lm, robot, loadcell
        self.faults = faults
        self.stats = stats
        stats.setdefault("send_ignored", 0)
        self.cmd = Command()
        self.t0 = 0.0  # rig time at the end of start-up: t = 0 of the run
        self.started = False
        self._n_read_faults = 0
        self._safe = False
        self._safe_t0 = NAN
        self._safe_F0 = 0.0
        self._F_sent = 0.0
        # the one Reading `read` fills, with its dicts' keys in their order
        drives = ("linear_motor", "steering_robot")
        self._rd = Reading(
            t=NAN, T_sen=NAN, T_em=NAN, omega_rot=NAN, phi_rot=NAN, temp=NAN, F_r=NAN, x_r=NAN, delta_sw=NAN,
            omega_sw=NAN, age=dict.fromkeys(("ecu", "loadcell", *drives, "ecu_status"), NAN),
            override_active=False, ecu_fault_bits=0, drive_state=dict.fromkeys(drives, ""), estop=False,
            faults=[], heartbeat_age=dict.fromkeys(drives, NAN))

    # ---- start-up -------------------------------------------------------------------------------
    def configure_devices(self, wait_until: WaitUntil, what_sensors: str) -> None:
        """Drives to OPERATION ENABLED, load-cell stream on (tared), the ECU's sensor values there."""
        self.lm.configure(wait_until)
        self.robot.configure(wait_until)
        self.loadcell.start(wait_until)
        wait_until(lambda: self.ecu.t_sensors > -math.inf, 0.1 + self.cfg.ecu.status_timeout,
                   f"ECU: no sensor {what_sensors}")

    def wait_ticks(self, pred: Callable[[], bool], timeout: float, what: str, before: Callable[[], None],
                   cycle: Callable[[], None]) -> None:
        """Lockstep wait: whole ticks of rig time (`before`, the check, `cycle`) until pred() holds."""
        n = max(1, int(math.ceil(timeout / self.dt)))
        for _ in range(n + 1):
            before()
            if pred():
                return
            cycle()
        raise EpsrigError(f"{what} (within {timeout:.3g} s)")

    def begin_run(self) -> float:
        """The run starts now: its t = 0 (returned, in rig time); commands are applied from here on."""
        self.t0 = self.clock.now()
        if isinstance(self.clock, MonotonicClock):
            self.clock.lateness.clear()
        self.started = True
        return self.t0

    # ---- the tick -------------------------------------------------------------------------------
    def send(self, cmd: Command) -> None:
        """The command for the next tick (ignored, and counted, while latched in the safe state)."""
        if self._safe:
            self.stats["send_ignored"] += 1
            return
        self.cmd = cmd

    def advance(self, cycle: Callable[[], None]) -> None:
        """One engine tick (`cycle`), once the rig has started."""
        if not self.started:
            raise EpsrigError("rig: advance() before start()")
        cycle()

    def outputs(self, t: float) -> None:
        """What the clients send in the tick at t: the command (once started), then their frames."""
        if self.started:  # during start-up the drives hold OPERATION ENABLED with zero set-points
            self.apply(t)
        self.ecu.transmit(t)
        self.lm.transmit(t)
        self.robot.transmit(t)

    def apply(self, t: float) -> None:
        """The command, or once latched the safe-state sequence, to the clients."""
        cmd = self.cmd
        if self._safe:
            ramp = self.cfg.limits.safe_ramp_time
            k = max(0.0, 1.0 - (t - self._safe_t0 + self.dt) / ramp)
            F = self._safe_F0 * k
            self.ecu.set_override(False, 0.0)
            self.lm.command(F != 0.0, CST, F)
            self.robot.quick_stop(True)
            self._F_sent = F
            return
        self.ecu.set_override(cmd.override_enable, cmd.T_override)
        m = cmd.lm_mode
        if m == LM_FORCE:
            self.lm.command(True, CST, cmd.F_lm)
            self._F_sent = cmd.F_lm
        elif m == LM_POSITION:
            self.lm.command(True, PP, 0.0, position=cmd.x_lm)
            self._F_sent = NAN
        else:
            self.lm.command(False, CST, 0.0)
            self._F_sent = 0.0
        r = cmd.robot_mode
        if r == ROBOT_VELOCITY:
            self.robot.command(True, PV, cmd.omega_sw)
        elif r == ROBOT_POSITION:
            self.robot.command(True, PP, 0.0, position=cmd.delta_sw)
        else:
            self.robot.command(False, PV, 0.0)

    def supervise(self, t: float) -> None:
        """Heartbeat consumer timeouts of the drives, after the tick."""
        hb = self.cfg.watchdogs.heartbeat
        self.lm.check_heartbeat(t, hb)
        self.robot.check_heartbeat(t, hb)

    def read(self) -> Reading:
        """The latest values, ages and new faults. The same `Reading` every call, filled in place
        (a tick builds no objects for it): a caller that keeps one copies it (`copy.deepcopy`)."""
        now = self.clock.now()
        ecu, lm, robot, lc = self.ecu, self.lm, self.robot, self.loadcell
        rd = self._rd
        faults = self.faults
        if len(faults) != self._n_read_faults:
            rd.faults = faults[self._n_read_faults:]
            self._n_read_faults = len(faults)
        elif rd.faults:
            rd.faults = []
        rd.t = now - self.t0
        rd.T_sen, rd.T_em, rd.omega_rot, rd.phi_rot = ecu.T_sen, ecu.T_em, ecu.omega_rot, ecu.phi_rot
        rd.temp = ecu.temp
        rd.F_r, rd.x_r, rd.delta_sw, rd.omega_sw = lc.F_r, lm.position, robot.position, robot.velocity
        age = rd.age
        age["ecu"] = now - ecu.t_sensors
        age["loadcell"] = now - lc.t_update
        age["linear_motor"] = now - lm.t_update
        age["steering_robot"] = now - robot.t_update
        age["ecu_status"] = now - ecu.t_status
        state = rd.drive_state
        state["linear_motor"] = lm.state
        state["steering_robot"] = robot.state
        hb = rd.heartbeat_age
        hb["linear_motor"] = now - lm.t_heartbeat
        hb["steering_robot"] = now - robot.t_heartbeat
        rd.override_state = ecu.override_state
        rd.override_active = ecu.override_state == 1
        rd.ecu_fault_bits = ecu.fault_bits
        rd.estop = lm.interlock or robot.interlock
        rd.F_lm_actual = lm.torque
        rd.safe = self._safe and self.is_safe()
        return rd

    # ---- safe state -----------------------------------------------------------------------------
    def is_safe(self) -> bool:
        """Every device confirmed the safe state, or cannot be reached and protects itself
        (ECU: its override timeout; drives: their SYNC watchdog) - see docs."""
        now = self.clock.now()
        # ECU: its status frame confirms the release, or - no valid status since the release was
        # sent - the ECU's own override timeout has passed (it either got our enable=0 frames, or
        # it got nothing and left override by itself)
        st = self.ecu.t_status
        ecu_ok = (st >= self._safe_t0 and self.ecu.override_state != 1) or (
            st < self._safe_t0 and now - self._safe_t0 >= self.cfg.ecu.override_timeout - 1e-9)
        lm = self.lm
        lm_stale = now - lm.t_update > lm.cfg.sync_watchdog + 0.002
        lm_ok = lm_stale or (self._F_sent == 0.0 and (abs(lm.torque) < 0.01 * lm.cfg.rated_torque
                                                        or (lm.state != "OPERATION ENABLED"
                                                            and not math.isfinite(lm.torque))))
        r = self.robot
        r_stale = now - r.t_update > r.cfg.sync_watchdog + 0.002
        # robot: quick stop acknowledged (set-point ramped to zero, holding standstill); the wheel
        # itself settles with the robot's velocity loop (its speed stays in the log)
        r_ok = r_stale or r.state != "OPERATION ENABLED"
        return ecu_ok and lm_ok and r_ok

    def safe_state(self, cycle: Callable[[], None], timeout: float = 0.05) -> float:
        """Override released, LM force ramped to zero (``limits.safe_ramp_time``), robot stopped
        (quick stop on its quick-stop deceleration).  Latches (later ``send`` is ignored), runs
        `cycle` tick by tick until every device confirmed it (or `timeout`), returns the rig time
        reached. ``timeout=0`` only latches: the caller keeps ticking (and logging) until
        ``Reading.safe``."""
        if not self._safe:
            self._safe = True
            self._safe_t0 = self.clock.now()
            lm = self.lm
            F = self._F_sent if math.isfinite(self._F_sent) else (lm.torque if math.isfinite(lm.torque) else 0.0)
            self._safe_F0 = F
        if not self.started or timeout <= 0:  # latch only: the caller ticks and watches Reading.safe
            return self.clock.now() - self.t0
        n = int(math.ceil(timeout / self.dt - 1e-9))
        for _ in range(n):
            cycle()
            if self.is_safe():
                break
        else:
            log.warning("rig: safe state not confirmed within %.0f ms", timeout * 1e3)
        return self.clock.now() - self.t0

    def settle(self, cycle: Callable[[], None]) -> None:
        """At close: the safe state of a started rig not yet latched; a failure is logged, never
        raised (closing must not mask the run's result)."""
        try:
            if self.started and not self._safe:
                self.safe_state(cycle)
        except Exception as e:  # noqa: BLE001 - closing must not mask the run's result
            log.warning("rig: safe state at close failed: %s", e)
