"""The CiA 402 drive state machine as tables, shared by the driver (``rig.cia402``) and the drive
emulators (``rig.sim.drives``), built on canopen's own tables (``canopen.profiles.p402``).

canopen describes the machine from the master's side: ``State402.SW_MASK`` (statusword ->
state), ``State402.TRANSITIONTABLE`` ((from, to) -> controlword command) and
``State402.next_state_indirect`` (the path towards OPERATION ENABLED).  The driver walks that
path (``controlword_towards``); the emulator reads it backwards: a controlword is decoded into
the command it carries (``command_of``, the CiA 402 controlword bit patterns) and the command
selects the transition (``next_state``).
"""

from __future__ import annotations

from canopen.nmt import NMT_STATES
from canopen.profiles.p402 import OperationMode, State402

# NMT state -> the byte a drive reports in its heartbeat (0: boot-up)
NMT_CODE = {name: code for code, name in NMT_STATES.items()}
NMT_BOOT_UP, NMT_OPERATIONAL = NMT_CODE["INITIALISING"], NMT_CODE["OPERATIONAL"]

# state names as canopen spells them
NOT_READY = "NOT READY TO SWITCH ON"
SOD = "SWITCH ON DISABLED"
RTSO = "READY TO SWITCH ON"
SO = "SWITCHED ON"
OE = "OPERATION ENABLED"
QSA = "QUICK STOP ACTIVE"
FRA = "FAULT REACTION ACTIVE"
FAULT = "FAULT"
UNKNOWN = "UNKNOWN"

# modes of operation (0x6060 / 0x6061) used on the rig
PP = OperationMode.PROFILED_POSITION
PV = OperationMode.PROFILED_VELOCITY
CSV = OperationMode.CYCLIC_SYNCHRONOUS_VELOCITY
CST = OperationMode.CYCLIC_SYNCHRONOUS_TORQUE
MODE_NAMES = {m: OperationMode.CODE2NAME[m] for m in (PP, PV, CSV, CST)}


def supported_bit(mode: int) -> int:
    """Bit of a mode in 'supported drive modes' (0x6502); 0 for no mode or an unknown one."""
    name = OperationMode.CODE2NAME.get(mode)
    return OperationMode.SUPPORTED.get(name, 0) if name is not None else 0


# controlword (0x6040) commands
CW_DISABLE_VOLTAGE = State402.CW_DISABLE_VOLTAGE
CW_QUICK_STOP = State402.CW_QUICK_STOP
CW_SHUTDOWN = State402.CW_SHUTDOWN
CW_SWITCH_ON = State402.CW_SWITCH_ON
CW_ENABLE = State402.CW_OPERATION_ENABLED
CW_FAULT_RESET = State402.TRANSITIONTABLE[(FAULT, SOD)]  # transition 15, on the rising edge of bit 7
# controlword bits of the profile modes
CW_NEW_SETPOINT, CW_IMMEDIATE, CW_RELATIVE, CW_HALT = 0x10, 0x20, 0x40, 0x100

# statusword (0x6041): the state bits per state, and the flags beside them
STATE_BITS = {name: bits for name, (_mask, bits) in State402.SW_MASK.items()}
SW_VOLTAGE_ENABLED, SW_REMOTE, SW_TARGET_REACHED = 0x0010, 0x0200, 0x0400
SW_INTERNAL_LIMIT, SW_SETPOINT_ACK = 0x0800, 0x1000
POWERED = frozenset({SO, OE, QSA, FRA})  # states with the power stage supplied (voltage enabled)

_SW_STATES = tuple(State402.SW_MASK.items())


def state_of(sw: int | None) -> str:
    """CiA 402 state name of a statusword (canopen's State402 masks)."""
    if sw is None:
        return UNKNOWN
    for name, (mask, bits) in _SW_STATES:
        if sw & mask == bits:
            return name
    return UNKNOWN


def controlword_towards(state: str, target: str) -> int:
    """The controlword that moves a drive in `state` one transition towards `target` (or holds
    it there), the path canopen's ``BaseNode402`` takes: the direct transition if there is one,
    otherwise the next state towards OPERATION ENABLED."""
    if state == target:
        return State402.CW_COMMANDS_CODE[target]
    direct = State402.TRANSITIONTABLE.get((state, target))
    if direct is not None:
        return direct
    return State402.TRANSITIONTABLE[(state, State402.next_state_indirect(state))]


def command_of(cw: int) -> int | None:
    """The command a controlword carries (CiA 402 bit patterns over bits 0-3 and 7), as the
    canopen controlword code of that command; None for no command."""
    if not cw & 0x2:
        return CW_DISABLE_VOLTAGE  # xxxx xx0x
    if cw & 0x6 == 0x2:
        return CW_QUICK_STOP  # xxxx x01x
    if cw & 0x87 == 0x06:
        return CW_SHUTDOWN  # 0xxx x110
    if cw & 0x8F == 0x07:
        return CW_SWITCH_ON  # 0xxx 0111
    if cw & 0x8F == 0x0F:
        return CW_ENABLE  # 0xxx 1111
    return None


_AUTOMATIC = ("START", NOT_READY, FRA, FAULT)  # left by the drive itself, or by the fault-reset edge
NEXT_STATE = {(frm, cmd): to for (frm, to), cmd in State402.TRANSITIONTABLE.items()
              if frm not in _AUTOMATIC}
# transitions 7 and 10 are also taken on quick stop, which canopen's table lists under disable
# voltage only; enable operation contains switch on, so in READY TO SWITCH ON it switches on (3)
NEXT_STATE.update({(RTSO, CW_QUICK_STOP): SOD, (SO, CW_QUICK_STOP): SOD, (RTSO, CW_ENABLE): SO})


def next_state(state: str, cw: int) -> str | None:
    """The state a controlword sends a drive in `state` to, None if it stays (FAULT and FAULT
    REACTION ACTIVE are not left by a controlword level: see ``CW_FAULT_RESET``)."""
    cmd = command_of(cw)
    return None if cmd is None else NEXT_STATE.get((state, cmd))
