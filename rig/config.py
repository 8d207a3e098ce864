"""`RigConfig`: the rig configuration (``config/rig.sim.toml``, ``config/rig.lab.toml``).

Tables (all quantities SI; strings with units such as ``"10 ms"`` are accepted):

* top level: ``kind`` (``"sim"`` | ``"lab"``), ``fs`` (engine tick rate, Hz), ``log_raw``.
* ``[buses.<name>]``: python-can bus per name: ``interface`` (socketcan, pcan, kvaser, vector,
  virtual, ...), ``channel``, ``bitrate``, ``fd``, ``options`` (extra python-can kwargs).
* ``[ecu]``: DBC file, bus, message names, override period and timeout, fault thresholds.
* ``[linear_motor]``, ``[steering_robot]``: CiA 402 node on a bus: node id, EDS, heartbeat,
  SYNC, units of the drive's position/velocity increments, profile parameters.
* ``[loadcell]``: serial port, baud rate, stream rate, tare.
* ``[limits]``: command clamps, slew rates and trip limits (the safety layer's; all required).
* ``[watchdogs]``: max age of each input stream and of the drives' heartbeats (all required).
* ``[emulation]``: behaviour of the simulated devices (ECU assist law, ramps) - sim only.

The simulated rig's config adds ``[sim]``, the plant physics (:class:`rig.sim.config.SimRigConfig`);
``rig.backends.load_rig`` reads a file into the model its ``kind`` names.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from epsrig.config import Q, Section, config_path
from epsrig.errors import EpsrigError
from rig.command import STREAMS


class CanBusConfig(Section):
    """One CAN bus, opened with ``can.Bus(interface=..., channel=..., bitrate=..., **options)``."""

    interface: str = "virtual"
    channel: str = "can0"
    bitrate: Q("bit/s", gt=0) = 500000.0
    fd: bool = False
    data_bitrate: Q("bit/s", gt=0) | None = None
    options: dict[str, str | int | float | bool] = {}


class EcuConfig(Section):
    """EPS ECU client (rig/ecu.py): frames laid out in the DBC (config/eps_ecu.dbc)."""

    bus: str = "ecu"
    dbc: str = "eps_ecu.dbc"
    msg_sensors: list[str] = ["EPS_Sensors1", "EPS_Sensors2"]
    msg_override: str = "EPS_OverrideCmd"
    msg_status: str = "EPS_Status"
    override_period: Q("s", gt=0, le=0.01) = 1e-3  # send period of the override frame
    override_timeout: Q("s", gt=0) = 10e-3  # the ECU's timeout (documented; the emulator uses it)
    status_timeout: Q("s", gt=0) = 50e-3  # status frame age that counts as a lost ECU
    bad_frames_fault: int = Field(3, ge=1)  # consecutive bad-CRC / repeated-counter frames = fault
    T_em_max: Q("Nm", gt=0) = 6.0  # ECU torque limit (emulator; lab: informational)


class DriveConfig(Section):
    """A CiA 402 drive (rig/cia402.py)."""

    bus: str = "drives"
    node_id: int = Field(ge=1, le=127)
    eds: str
    heartbeat_period: Q("s", gt=0, le=1.0) = 10e-3  # written to the drive's 0x1017
    sync_watchdog: Q("s", ge=0, le=1.0) = 10e-3  # written to 0x2010 (drive faults without SYNC)
    sdo_timeout: Q("s", gt=0) = 0.5
    state_timeout: Q("s", gt=0) = 1.0  # CiA 402 transitions and NMT boot-up at start
    position_unit: float = Field(gt=0)  # SI (m or rad) per position increment
    velocity_unit: float = Field(gt=0)  # SI (m/s or rad/s) per velocity increment
    rated_torque: float = Field(gt=0)  # 0x6076 in SI (N or Nm): 1 per mille of it = 1 target unit
    position_offset: float = 0.0  # SI value of position increment 0 (rig zero = rack/wheel centre)
    direction: Literal[1, -1] = 1  # +1: drive + = rig + (x_r or delta_sw)
    profile_velocity: float = Field(gt=0)  # SI, profile position mode
    profile_acceleration: float = Field(gt=0)  # SI, profile modes
    quick_stop_deceleration: float = Field(gt=0)  # SI, 0x6085
    quick_stop_option: int = Field(2, ge=0, le=8)  # 0x605A (2: ramp on quick-stop decel, then disable)
    max_torque: float = Field(gt=0)  # SI, 0x6072 (force/torque limit of the drive)


class LinearMotorConfig(DriveConfig):
    node_id: int = Field(2, ge=1, le=127)
    eds: str = "linear_motor.eds"
    position_unit: Q("m", gt=0) = 1e-6
    velocity_unit: Q("m/s", gt=0) = 1e-6
    rated_torque: Q("N", gt=0) = 1000.0
    position_offset: Q("m") = 0.0
    profile_velocity: Q("m/s", gt=0) = 0.05
    profile_acceleration: float = Field(1.0, gt=0)  # m/s^2
    quick_stop_deceleration: float = Field(5.0, gt=0)  # m/s^2
    max_torque: Q("N", gt=0) = 5000.0
    force_slope: Q("N/s", gt=0) = 1.0e6  # 0x6087 torque slope in CST mode


class SteeringRobotConfig(DriveConfig):
    node_id: int = Field(3, ge=1, le=127)
    eds: str = "steering_robot.eds"
    position_unit: Q("rad", gt=0) = 2 * math.pi / 2**17
    velocity_unit: Q("rad/s", gt=0) = 1e-4
    rated_torque: Q("Nm", gt=0) = 30.0
    position_offset: Q("rad") = 0.0
    profile_velocity: Q("rad/s", gt=0) = 2.0
    profile_acceleration: Q("rad/s^2", gt=0) = 200.0
    quick_stop_deceleration: Q("rad/s^2", gt=0) = 1000.0
    max_torque: Q("Nm", gt=0) = 30.0
    quick_stop_option: int = Field(6, ge=0, le=8)  # 6: ramp to standstill and hold (wheel not released)


class LoadcellConfig(Section):
    """Load-cell amplifier on a serial port (rig/loadcell.py, protocol rig/loadcell_protocol.py)."""

    port: str = "auto"  # device path; "auto" in sim = the emulator's pseudo-terminal
    baudrate: int = Field(460800, ge=9600)
    rate: Q("Hz", gt=0, le=2000) = 1000.0
    tare_on_start: bool = True
    tare_samples: int = Field(64, ge=1, le=65535)
    command_timeout: Q("s", gt=0) = 0.5
    scale: float = 1.0  # F_r = sign/scale correction applied to the amplifier value
    garbage_fault_bytes: int = Field(64, ge=1)  # skipped bytes within 100 ms that are a fault


class Limits(Section):
    """The rig's limits: command clamps, slew rates and trip levels of the safety layer
    (procedures/safety.py) and the safe-state ramp of the rig, one model for both. Every key is
    required and unknown keys are errors: a rig config that misses a limit refuses to start, no
    limit is guessed or defaulted."""

    x_r_soft: Q("m", gt=0, le=0.075, allow_inf_nan=False)  # |x_r| beyond = fault (end stops at 0.075 m)
    F_r_max: Q("N", gt=0, allow_inf_nan=False)  # |F_r| measured beyond = fault
    T_override_max: Q("Nm", gt=0, allow_inf_nan=False)  # |T_override| command clamp (motor side)
    F_lm_max: Q("N", gt=0, allow_inf_nan=False)  # |F_lm| command clamp
    omega_sw_max: Q("rad/s", gt=0, allow_inf_nan=False)  # |omega_sw| command clamp
    omega_sw_trip: Q("rad/s", gt=0, allow_inf_nan=False)  # |omega_sw| measured beyond = fault
    dT_override_max: Q("Nm/s", gt=0, allow_inf_nan=False)  # override torque slew rate
    dF_lm_max: Q("N/s", gt=0, allow_inf_nan=False)  # linear-motor force slew rate
    domega_sw_max: Q("rad/s^2", gt=0, allow_inf_nan=False)  # steering-wheel speed slew rate
    F_lm_track_max: Q("N", gt=0, allow_inf_nan=False)  # |F_r + F_lm sent| beyond for track_ticks = fault
    track_ticks: int = Field(ge=1, le=1000)  # ticks (the LM force loop and the load cell lag a few ms)
    safe_ramp_time: Q("s", gt=0, le=0.02)  # rig.safe_state(): LM force ramp to zero


class Watchdogs(Section):
    """Max age of every input stream (s), all required; the safety layer faults beyond them."""

    ecu: Q("s", gt=0, allow_inf_nan=False)
    loadcell: Q("s", gt=0, allow_inf_nan=False)
    linear_motor: Q("s", gt=0, allow_inf_nan=False)
    steering_robot: Q("s", gt=0, allow_inf_nan=False)
    heartbeat: Q("s", gt=0, allow_inf_nan=False)  # drive heartbeat consumer timeout

    def streams(self) -> dict[str, float]:
        """stream -> max age (s) of the input streams of `Reading.age`."""
        return {s: getattr(self, s) for s in STREAMS}


class EmulationConfig(Section):
    """Behaviour of the simulated devices (rig/sim/*_emulator.py). Not used on the lab rig."""

    assist_gain: Q("1", ge=0) = 1.0  # ECU assist law: T_em = gain * (i_pi/i_APA) * T_sen(dead-banded)
    assist_deadband: Q("Nm", ge=0) = 0.2  # |T_sen| below = no assist
    override_ramp: Q("Nm/s", gt=0) = 50.0  # ramp-out rate of the override torque after timeout
    loadcell_overload: Q("N", gt=0) = 10000.0  # amplifier overload threshold (status bit)
    fault_duration: Q("s", gt=0) = 0.2  # duration of a loadcell_garbage burst


class RigConfig(Section):
    """The rig: ``kind`` sim or lab, buses, devices, limits, watchdogs."""

    kind: Literal["sim", "lab"] = "sim"
    name: str = ""
    fs: Q("Hz", gt=0, le=10000) = 1000.0
    log_raw: bool = True  # keep raw CAN frames / serial chunks for rig.drain_raw()
    buses: dict[str, CanBusConfig] = {
        "ecu": CanBusConfig(channel="eps_ecu"),
        "drives": CanBusConfig(channel="rig_canopen", bitrate=1000000.0),
    }
    ecu: EcuConfig = EcuConfig()
    linear_motor: LinearMotorConfig = LinearMotorConfig()
    steering_robot: SteeringRobotConfig = SteeringRobotConfig()
    loadcell: LoadcellConfig = LoadcellConfig()
    limits: Limits
    watchdogs: Watchdogs
    emulation: EmulationConfig = EmulationConfig()

    @model_validator(mode="after")
    def _check(self):
        for who, bus in (("ecu", self.ecu.bus), ("linear_motor", self.linear_motor.bus),
                         ("steering_robot", self.steering_robot.bus)):
            if bus not in self.buses:
                raise ValueError(f"{who}.bus = {bus!r} is not a table of [buses] ({', '.join(self.buses)})")
        lm, sr = self.linear_motor, self.steering_robot
        if lm.bus == sr.bus and lm.node_id == sr.node_id:
            raise ValueError(f"linear_motor and steering_robot share node id {lm.node_id} on bus {lm.bus}")
        return self


def config_file(name: str, key: str) -> Path:
    """A file named in the rig config (DBC, EDS): absolute, or looked up in the config folders
    (`epsrig.config.config_dirs`) like every config file."""
    p = Path(name)
    if not p.is_absolute():
        return config_path(p, f"rig config key {key}")
    if not p.exists():
        raise EpsrigError(f"rig config key {key}: file {p} not found")
    return p
