"""The signal-level simulated rig (``transport = "direct"``, ``--rig sim-direct``): the same plant,
sensors, hidden effects, mismatch options and device behaviour as the protocol-level rig, without
CAN frames, CANopen services or serial bytes in between.

`DirectRig` is a `rig.rig.Rig` whose device clients (``rig.sim.direct_devices``) hand decoded values
and commands straight to the emulated devices; the tick, the safe-state sequence and the `Reading`
are the rig's own code. Values are rounded as the protocols round them (DBC scales, drive increments,
the load cell's mN), so a seeded run gives the protocol rig's decoded signals within that rounding.
`drain_raw` is always empty: the log of a direct run has no raw channels.

It is for long procedures, seed studies and analysis tests; protocol and driver work needs the
protocol rig. Faults that exist only on the wire (a bad E2E CRC, garbage bytes, a bus-off
controller) are refused when the rig opens.
"""

from __future__ import annotations

import math

from epsrig.errors import EpsrigError
from rig.clock import MonotonicClock
from rig.config import config_file
from rig.rig import Rig
from rig.sim.bus import LockstepBus
from rig.sim.direct_devices import (
    DirectDrive,
    DirectEcu,
    DirectLinearMotor,
    DirectLoadcell,
    DirectSteeringRobot,
)
from rig.sim.ecu_emulator import EcuEmulator
from rig.sim.faults import FaultSchedule, parse_fault
from rig.sim.plant import Plant
from rig.sim.world import physics_step

#: fault kinds that only exist at the frame / byte level
WIRE_FAULTS = ("ecu_bad_crc", "loadcell_garbage", "bus_off", "can_bus_error", "serial_closed")


class DirectWorld:
    """The plant and the device emulators, stepped once per tick (the protocol world's order:
    faults, commands taken over, actuator outputs, physics, measured values)."""

    def __init__(self, cfg, seed: int, faults, clock, ecu: DirectEcu, lm: DirectDrive, robot: DirectDrive,
                 lc: DirectLoadcell):
        self.cfg, self.clock, self.dt = cfg, clock, 1.0 / cfg.fs
        self.plant = Plant(cfg.sim, seed, dt=self.dt)
        self.ecu_client, self.lm_client, self.robot_client = ecu, lm, robot
        # what rig.sim.faults acts on
        self.ecu, self.lm, self.robot, self.lc = ecu.emu, lm.emu, robot.emu, lc
        self.faults = FaultSchedule(faults)
        self.meas = self.plant.measure()
        self.t_run0 = math.inf
        self.ticks = 0

    def set_bus_off(self, bus_name: str) -> None:
        raise EpsrigError("bus_off: there is no bus on the signal-level rig")

    def step(self, t: float) -> None:
        if t >= self.t_run0:
            self.faults.apply(t - self.t_run0, self)
        self.ecu_client.take_over(t)
        self.lm_client.take_over()
        self.robot_client.take_over()
        dt = self.dt
        self.meas = meas = physics_step(self.plant, self.ecu, self.lm, self.robot, self.meas, t, dt)
        t1 = t + dt
        self.lm.after_step(t1, meas["x_r"], None)
        self.robot.after_step(t1, meas["delta_sw"], meas["omega_sw"])
        self.lc.transmit(t1, meas["F_r"], dt)
        self.ticks += 1


def check_faults(specs) -> None:
    for f in specs:
        if f.kind in WIRE_FAULTS:
            raise EpsrigError(f"--fault {f.name}: a frame/byte-level fault, not on the signal-level rig "
                              f"(transport = 'direct'); use --rig sim")


class DirectRig(Rig):
    """`rig.rig.Rig` on the signal-level world (module docstring)."""

    def __init__(self, cfg, seed: int, faults, clock):
        specs = [parse_fault(f) for f in faults or []]
        check_faults(specs)
        self.cfg = cfg
        self.dt = 1.0 / float(cfg.fs)
        self.clock = clock
        self.faults = []
        self._n_read_faults = 0
        self._closed = False
        self._raw_can = None
        dt = self.dt
        p = cfg.sim.plant
        self._dead_bus = LockstepBus(f"direct#{id(self)}")  # the emulators' CANopen stack needs one; unused
        ecu_emu = EcuEmulator(None, config_file(cfg.ecu.dbc, "ecu.dbc"), cfg.ecu, cfg.emulation, p.i_pi,
                              p.i_APA, p.T_em_max)
        self.ecu = DirectEcu(ecu_emu, cfg.ecu, config_file(cfg.ecu.dbc, "ecu.dbc"), clock, self.faults)
        self.ecu.T_limit = cfg.limits.T_override_max
        drives = []
        for name, dcfg, emu_cls in (("linear_motor", cfg.linear_motor, DirectLinearMotor),
                                    ("steering_robot", cfg.steering_robot, DirectSteeringRobot)):
            eds = config_file(dcfg.eds, f"{name}.eds")
            emu = emu_cls(self._dead_bus, name, dcfg, eds, dt)
            drives.append(DirectDrive(name, name, emu, dcfg, eds, clock, self.faults))
        self.lm, self.robot = drives
        self.loadcell = DirectLoadcell(cfg.loadcell, cfg.emulation.loadcell_overload, clock, self.faults)
        self.world = DirectWorld(cfg, seed, specs, clock, self.ecu, self.lm, self.robot, self.loadcell)
        self._init_run_state()

    # the lockstep start-up of Rig._wait_until: nothing to service, the load cell is "polled"
    def _service_now(self) -> None:
        """The devices answer at once (no requests in flight)."""

    def _poll_serial(self, t: float) -> None:
        self.loadcell.poll(t)

    def start(self) -> None:
        """Drives to OPERATION ENABLED, load-cell stream on (tared), ECU alive."""
        if self.started:
            return
        self.lm.configure(self._wait_until)
        self.robot.configure(self._wait_until)
        self.loadcell.start(self._wait_until)
        self._wait_until(lambda: self.ecu.t_sensors > -math.inf, 0.1 + self.cfg.ecu.status_timeout,
                         "ECU: no sensor values")
        self.t0 = self.clock.now()
        self.world.t_run0 = self.t0
        if isinstance(self.clock, MonotonicClock):
            self.clock.lateness.clear()
        self.started = True

    def _cycle(self) -> None:
        t = self.clock.now()
        self.loadcell.poll(t)
        if self.started:
            self._apply(t)
        self.ecu.transmit(t)
        self.lm.transmit(t)
        self.robot.transmit(t)
        self.world.step(t)
        self.clock.tick()
        t1 = self.clock.now()
        self.ecu.receive(t1, self.world.meas)
        self.lm.receive(t1)
        self.robot.receive(t1)
        hb = self.cfg.watchdogs.heartbeat
        self.lm.check_heartbeat(t1, hb)
        self.robot.check_heartbeat(t1, hb)

    def idle_tick(self) -> None:
        self.world.step(self.clock.now())
        self.clock.tick()
        self.loadcell.poll(self.clock.now())

    def drain_raw(self) -> tuple[list, list]:
        """Nothing on a wire: always empty."""
        return [], []

    def _release(self) -> None:
        self._dead_bus.shutdown()
