"""The simulated world: the plant + the device emulators on the same buses as the drivers.

``World.step(t)`` is one engine tick (1/fs) in lockstep with the rig's virtual clock:

1. scheduled faults whose time has come are applied (``rig.sim.faults``);
2. every emulator drains its bus / pty: override frames, SYNC + RPDOs, SDO, NMT, serial commands
   (all sent by the drivers *before* this step, so the order is fixed and deterministic);
3. the emulators compute their actuator outputs: ECU motor-torque demand, linear-motor force,
   steering-robot mode and speed;
4. ``Plant.step(dt, T_em_demand, F_lm, robot_mode, omega_sw_cmd)`` advances the physics;
5. the emulators send what the devices send at the end of the cycle, from ``Plant.measure()``:
   ECU sensor frames (+ status every 10 ms), TPDOs for the SYNC of this tick, heartbeats, EMCY,
   load-cell DATA frames.

``service()`` runs step 2 only (no physics, no time): used while the rig starts up, so that
canopen's blocking SDO requests are answered synchronously (see ``rig.rig.Rig.start``). The rig
reaches the world through ``rig.sim.backend.SimBackend`` only.

The world never imports ``estimator`` or ``identification``.
"""

from __future__ import annotations

import math

from rig.config import config_file
from rig.sim.bus import LockstepBus, interface_down
from rig.sim.config import SimRigConfig
from rig.sim.drives.linear_motor import LinearMotorEmulator
from rig.sim.drives.steering_robot import SteeringRobotEmulator
from rig.sim.ecu_emulator import EcuEmulator
from rig.sim.faults import FaultSchedule
from rig.sim.loadcell_emulator import LoadcellEmulator
from rig.sim.plant import Plant


def physics_step(plant: Plant, ecu, lm, robot, meas: dict, t: float, dt: float) -> dict:
    """Steps 3-4 of a tick: the devices' actuator outputs from the last measurement, the physics;
    returns the new measurement (``Plant.measure()``)."""
    T_dem = ecu.demand(t, meas["T_sen"], dt)
    F_lm, _, _ = lm.output(t, meas)
    _, mode, w_cmd = robot.output(t, meas)
    plant.step(dt, T_dem, F_lm, mode, w_cmd)
    return plant.measure()


class World:
    def __init__(self, cfg: SimRigConfig, seed: int, faults, channels: dict[str, str], clock,
                 bus_factory=None, loadcell_link: str = "pty"):
        self.cfg = cfg
        self.clock = clock
        self.dt = 1.0 / cfg.fs
        self.plant = Plant(cfg.sim, seed, dt=self.dt)
        make = bus_factory or (lambda ch: LockstepBus(ch, clock=clock))
        # one endpoint per device, like one CAN controller per device on the real bus
        self.buses = {dev: make(channels[bus]) for dev, bus in (
            ("ecu", cfg.ecu.bus), ("linear_motor", cfg.linear_motor.bus),
            ("steering_robot", cfg.steering_robot.bus))}
        p = cfg.sim.plant
        self.ecu = EcuEmulator(self.buses["ecu"], config_file(cfg.ecu.dbc, "ecu.dbc"), cfg.ecu,
                               cfg.emulation, p.i_pi, p.i_APA, p.T_em_max)
        self.lm = LinearMotorEmulator(self.buses["linear_motor"], "linear_motor", cfg.linear_motor,
                                      config_file(cfg.linear_motor.eds, "linear_motor.eds"), self.dt)
        self.robot = SteeringRobotEmulator(self.buses["steering_robot"], "steering_robot", cfg.steering_robot,
                                           config_file(cfg.steering_robot.eds, "steering_robot.eds"), self.dt)
        self.lc = LoadcellEmulator(cfg.loadcell.baudrate, cfg.emulation.loadcell_overload, seed,
                                   link=loadcell_link)
        self.faults = FaultSchedule(faults)
        self.meas = self.plant.measure()
        self.driver_buses: dict[str, object] = {}  # the rig's endpoints (for bus_off)
        self.t_run0 = math.inf  # rig time at which the run (t = 0 of the faults) started
        self.ticks = 0

    @property
    def loadcell_port(self) -> str:
        return self.lc.port

    def set_bus_off(self, bus_name: str) -> None:
        b = self.driver_buses.get(bus_name)
        if isinstance(b, LockstepBus):  # python-can's VirtualBus has no bus-off state
            b.set_bus_off()

    def set_bus_down(self, bus_name: str) -> None:
        """The rig's interface on `bus_name` goes away (``can_bus_error``)."""
        b = self.driver_buses.get(bus_name)
        if b is not None:
            interface_down(b)

    def service(self) -> None:
        """Answer pending requests (SDO, NMT, serial commands) without advancing physics."""
        t = self.clock.now()
        self.ecu.process_rx(t)
        self.lm.process_rx(t)
        self.robot.process_rx(t)
        self.lc.process_rx(t)

    def step(self, t: float) -> None:
        """One tick starting at rig time t (see module docstring)."""
        if t >= self.t_run0:
            self.faults.apply(t - self.t_run0, self)
        ecu, lm, robot, lc = self.ecu, self.lm, self.robot, self.lc
        ecu.process_rx(t)
        lm.process_rx(t)
        robot.process_rx(t)
        lc.process_rx(t)
        dt = self.dt
        self.meas = meas = physics_step(self.plant, ecu, lm, robot, self.meas, t, dt)
        t1 = t + dt
        ecu.transmit(t1, meas)
        lm.after_step(t1, meas["x_r"], None)
        robot.after_step(t1, meas["delta_sw"], meas["omega_sw"])
        lc.transmit(t1, meas["F_r"], dt)
        self.ticks += 1

    def close(self) -> None:
        self.lc.close()
        for b in self.buses.values():
            try:
                b.shutdown()
            except Exception:  # noqa: BLE001 - best effort at teardown
                pass


