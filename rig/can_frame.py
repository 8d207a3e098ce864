"""A standard CAN data frame as a `can.Message`, built without the constructor's keyword handling.

``can.Message(arbitration_id=..., data=..., is_extended_id=False)`` spends most of its ~0.6 us on
parsing its thirteen keyword arguments; the rig and the simulated devices build several frames a
tick. `data_frame` sets the same fields directly (~0.2 us). At import it is compared, field by
field, with the constructor's result; should a python-can release add a field it does not set,
`data_frame` is the constructor itself, so a frame never lacks a field.
"""

from __future__ import annotations

import can

_new = can.Message.__new__


def _direct(arbitration_id: int, data) -> can.Message:
    m = _new(can.Message)
    m.timestamp = 0.0
    m.arbitration_id = arbitration_id
    m.is_extended_id = False
    m.is_remote_frame = False
    m.is_error_frame = False
    m.channel = None
    m.is_fd = False
    m.is_rx = True
    m.bitrate_switch = False
    m.error_state_indicator = False
    m.data = data if type(data) is bytearray else bytearray(data)  # what the constructor stores
    m.dlc = len(m.data)
    return m


def _constructed(arbitration_id: int, data) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False, check=False)


def _fields(m: can.Message) -> dict:
    return {k: getattr(m, k, AttributeError) for k in can.Message.__slots__ if k != "__weakref__"}


def _same(arbitration_id: int, data: bytes) -> bool:
    a, b = _direct(arbitration_id, data), _constructed(arbitration_id, data)
    return _fields(a) == _fields(b) and type(a.data) is type(b.data)


#: data_frame(arbitration_id, data) -> the can.Message of a standard (11-bit) data frame
data_frame = _direct if _same(0x123, b"\x01\x02") and _same(0x80, b"") else _constructed
