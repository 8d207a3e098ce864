"""The signal-level simulated rig (``transport = "direct"``, ``--rig sim-direct``): the same plant,
sensors, hidden effects, mismatch options and device behaviour as the protocol-level rig, without
CAN frames, CANopen services or serial bytes in between.

`DirectRig`'s device clients (``rig.sim.direct_devices``) hand decoded values and commands straight
to the emulated devices; the command, the safe-state sequence and the `Reading` are the protocol
rig's code (`rig.control.RigControl`, which both rigs compose). Values are rounded as the protocols
round them (DBC scales, drive increments, the load cell's mN), so a seeded run gives the protocol
rig's decoded signals within that rounding. `drain_raw` is always empty: the log of a direct run
has no raw channels.

It is for long procedures, seed studies and analysis tests; protocol and driver work needs the
protocol rig. Faults that exist only on the wire (a bad E2E CRC, garbage bytes, a bus-off
controller) are refused when the rig opens.
"""

from __future__ import annotations

import math

from epsrig.errors import EpsrigError
from rig.command import Command, Reading
from rig.config import config_file
from rig.control import RigControl
from rig.ecu import RigFault
from rig.sim.bus import LockstepBus
from rig.sim.config import SimRigConfig
from rig.sim.direct_devices import (
    K_DELTA_SW,
    K_F_R,
    K_OMEGA_SW,
    K_T_SEN,
    K_X_R,
    DirectDrive,
    DirectEcu,
    DirectLinearMotor,
    DirectLoadcell,
    DirectSteeringRobot,
)
from rig.sim.ecu_emulator import EcuEmulator
from rig.sim.faults import FaultSchedule, FaultSpec
from rig.sim.plant import Plant

#: fault kinds that only exist at the frame / byte level
WIRE_FAULTS = ("ecu_bad_crc", "loadcell_garbage", "bus_off", "can_bus_error", "serial_closed")


class DirectWorld:
    """The plant and the device emulators, stepped once per tick (the protocol world's order:
    faults, commands taken over, actuator outputs, physics, measured values).

    The measured values of the last tick are kept as the plant's list in ``MEAS_NAMES`` order
    (`values`, indexed by the ``K_*`` positions): the devices read a few of them every tick, and a
    dict of them (`meas`) is built only for the rare reader that asks by name (a fault)."""

    def __init__(self, cfg, seed: int, faults, clock, ecu: DirectEcu, lm: DirectDrive, robot: DirectDrive,
                 lc: DirectLoadcell):
        self.cfg, self.clock, self.dt = cfg, clock, 1.0 / cfg.fs
        self.plant = Plant(cfg.sim, seed, dt=self.dt)
        self.ecu_client, self.lm_client, self.robot_client = ecu, lm, robot
        # what rig.sim.faults acts on
        self.ecu, self.lm, self.robot, self.lc = ecu.emu, lm.emu, robot.emu, lc
        self.faults = FaultSchedule(faults)
        self._scheduled = bool(faults)  # without faults no tick needs the schedule
        self.values = self.plant.measured()
        self.meas_array = self.plant.measured_array  # the plant writes it in place: one array for the run
        self.t_run0 = math.inf
        self.ticks = 0

    @property
    def meas(self) -> dict[str, float]:
        """The measured values of the last tick by name (``Plant.measure()``)."""
        return self.plant.measure()

    def set_bus_off(self, bus_name: str) -> None:
        raise EpsrigError("bus_off: there is no bus on the signal-level rig")

    def step(self, t: float) -> None:
        if self._scheduled and t >= self.t_run0:
            self.faults.apply(t - self.t_run0, self)
        self.ecu_client.take_over(t)
        self.lm_client.take_over()
        self.robot_client.take_over()
        dt = self.dt
        lm, robot, plant = self.lm, self.robot, self.plant
        # the protocol world's physics_step, on the value list
        m = self.values
        T_dem = self.ecu.demand(t, m[K_T_SEN], dt)
        F_lm = lm.output(t, m)[0]
        _, mode, w_cmd = robot.output(t, m)
        plant.step(dt, T_dem, F_lm, mode, w_cmd)
        self.values = m = plant.measured()
        t1 = t + dt
        lm.after_step(t1, m[K_X_R], None)
        robot.after_step(t1, m[K_DELTA_SW], m[K_OMEGA_SW])
        self.lc.transmit(t1, m[K_F_R], dt)
        self.ticks += 1


def check_faults(specs) -> None:
    for f in specs:
        if f.kind in WIRE_FAULTS:
            raise EpsrigError(f"--fault {f.name}: a frame/byte-level fault, not on the signal-level rig "
                              f"(transport = 'direct'); use --rig sim")


class DirectRig:
    """The rig on the signal-level world (module docstring): the clients of
    ``rig.sim.direct_devices`` driven by a `rig.control.RigControl`, as `rig.rig.Rig` drives its
    protocol clients; the engine sees both through the same rig interface."""

    def __init__(self, cfg: SimRigConfig, seed: int, faults: list[FaultSpec], clock):
        check_faults(faults)
        self.cfg = cfg
        self.clock = clock
        self.faults: list[RigFault] = []
        self.stats = {"send_ignored": 0}
        self._closed = False
        dt = 1.0 / float(cfg.fs)
        p = cfg.sim.plant
        self._dead_bus = LockstepBus(f"direct#{id(self)}")  # the emulators' CANopen stack needs one; unused
        dbc = config_file(cfg.ecu.dbc, "ecu.dbc")
        ecu_emu = EcuEmulator(None, dbc, cfg.ecu, cfg.emulation, p.i_pi, p.i_APA, p.T_em_max)
        self.ecu = DirectEcu(ecu_emu, cfg.ecu, dbc, clock, self.faults)
        self.ecu.T_limit = cfg.limits.T_override_max
        drives = []
        for name, dcfg, emu_cls in (("linear_motor", cfg.linear_motor, DirectLinearMotor),
                                    ("steering_robot", cfg.steering_robot, DirectSteeringRobot)):
            eds = config_file(dcfg.eds, f"{name}.eds")
            emu = emu_cls(self._dead_bus, name, dcfg, eds, dt)
            drives.append(DirectDrive(name, name, emu, dcfg, eds, clock, self.faults))
        self.lm, self.robot = drives
        self.loadcell = DirectLoadcell(cfg.loadcell, cfg.emulation.loadcell_overload, clock, self.faults)
        self.world = DirectWorld(cfg, seed, faults, clock, self.ecu, self.lm, self.robot, self.loadcell)
        self.control = RigControl(cfg, clock, self.ecu, self.lm, self.robot, self.loadcell, self.faults,
                                  self.stats)

    def _poll(self) -> None:
        self.loadcell.poll(self.clock.now())

    def wait_until(self, pred, timeout: float, what: str) -> None:
        """Whole ticks of rig time until pred() holds (the devices answer at once: no requests in
        flight), or EpsrigError(what)."""
        self.control.wait_ticks(pred, timeout, what, self._poll, self._cycle)

    def start(self) -> None:
        """Drives to OPERATION ENABLED, load-cell stream on (tared), ECU alive."""
        if self.control.started:
            return
        self.control.configure_devices(self.wait_until, "values")
        self.world.t_run0 = self.control.begin_run()

    def _cycle(self) -> None:
        clock, world, control = self.clock, self.world, self.control
        t = clock.now()
        self.loadcell.poll(t)
        control.outputs(t)
        world.step(t)
        t1 = clock.tick()
        self.ecu.receive(t1, world.meas_array)
        self.lm.receive(t1)
        self.robot.receive(t1)
        control.supervise(t1)

    def send(self, cmd: Command) -> None:
        """The command for the next tick (`RigControl.send`)."""
        self.control.send(cmd)

    def advance(self) -> None:
        """One engine tick."""
        self.control.advance(self._cycle)

    def read(self) -> Reading:
        """Latest values, ages and new faults: the rig's one Reading, filled in place
        (`RigControl.read`)."""
        return self.control.read()

    def safe_state(self, timeout: float = 0.05) -> float:
        """The safe-state sequence, ticking until confirmed (`RigControl.safe_state`)."""
        return self.control.safe_state(self._cycle, timeout)

    def drain_raw(self) -> tuple[list, list]:
        """Nothing on a wire: always empty."""
        return [], []

    def close(self) -> None:
        """The safe state (when the run has not reached it); nothing else is held."""
        if self._closed:
            return
        self._closed = True
        self.control.settle(self._cycle)
        self._dead_bus.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_direct_rig(cfg: SimRigConfig, clock, *, seed: int, faults: list[FaultSpec], sim_bus: str,
                    loadcell_link: str) -> DirectRig:
    """The signal-level rig (`rig.backends.BACKENDS` entry "sim-direct"); it has no buses or serial
    line, so `sim_bus` and `loadcell_link` do not apply."""
    return DirectRig(cfg, seed, faults, clock)
