"""What goes into the rig and what comes out of it, one tick at a time: `Command` and `Reading`.

Plain data (no bus, no driver), so the procedure layer and its tests use them without a rig.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rig.ecu import RigFault

#: Command.lm_mode
LM_OFF, LM_FORCE, LM_POSITION = 0, 1, 2
#: Command.robot_mode
ROBOT_FREE, ROBOT_VELOCITY, ROBOT_POSITION = 0, 1, 2
#: input streams with an age in `Reading.age` (and a watchdog in the safety layer)
STREAMS = ("ecu", "loadcell", "linear_motor", "steering_robot")
NAN = math.nan


@dataclass(slots=True)
class Command:
    """What the actuators should do from the next tick on (SI units, rig sign conventions).

    override_enable / T_override: EPS motor torque override (Nm, motor side, + drives +omega_rot).
    lm_mode: LM_OFF (power stage off), LM_FORCE (cyclic force F_lm, N, + pushes the rack to +x_r),
        LM_POSITION (profile position to x_lm, m).
    robot_mode: ROBOT_FREE (released, wheel free), ROBOT_VELOCITY (profile velocity omega_sw,
        rad/s), ROBOT_POSITION (profile position to delta_sw, rad).
    """

    override_enable: bool = False
    T_override: float = 0.0
    lm_mode: int = LM_OFF
    F_lm: float = 0.0
    robot_mode: int = ROBOT_FREE
    omega_sw: float = 0.0
    x_lm: float = NAN
    delta_sw: float = NAN

    LM_OFF = LM_OFF
    LM_FORCE = LM_FORCE
    LM_POSITION = LM_POSITION


@dataclass(slots=True)
class Reading:
    """Latest decoded values (NaN until first received) and the rig's supervision state.

    age[stream]: seconds since the stream's last valid update ('ecu': both sensor frames,
    'loadcell', 'linear_motor', 'steering_robot': every-SYNC TPDOs, 'ecu_status': the 10 ms
    status frame); heartbeat_age[drive] likewise.
    faults: fault messages (``RigFault``: .source, .kind, .detail, str()) new since the last read.
    safe: True while the rig is latched in the safe state and every device confirmed it.
    """

    t: float
    T_sen: float
    T_em: float
    omega_rot: float
    phi_rot: float
    temp: float
    F_r: float
    x_r: float
    delta_sw: float
    omega_sw: float
    age: dict
    override_active: bool
    ecu_fault_bits: int
    drive_state: dict
    estop: bool
    faults: list[RigFault]
    heartbeat_age: dict = field(default_factory=dict)
    override_state: int = 0
    F_lm_actual: float = NAN
    safe: bool = False
