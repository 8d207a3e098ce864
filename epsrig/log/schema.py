"""The epsrig log schema: what each kind of channel carries and the writer's defaults.

* Signal channels (``/signals``, ``/estimator``, ...): ``cdr`` with a ``ros2msg`` schema
  ``float64 t\\nfloat64 t_sen\\n...`` (field names spelled as ROS 2 tools accept them, the names as
  given in the channel metadata ``signals``): every message has the same byte layout, the CDR
  encapsulation header then float64 fields, ``t`` first.
* Raw CAN frames (``/can/<bus>``): ``cdr``, schema ``epsrig/msg/CanFrame`` (CAN_SCHEMA).
* Raw serial chunks (``/serial/<device>``): ``cdr``, ``float64 t\\nuint8[] data`` (variable size).
* Procedure events (``/events``): ``json`` with a jsonschema schema (EVENT_SCHEMA).
* Run metadata: Metadata record ``run`` (every value a JSON string); on close ``run_end``.

Every channel's metadata holds ``epsrig.kind`` (signals, can, serial, events).
"""

from __future__ import annotations

PROFILE = ""
LIBRARY = "epsrig-logfile/1"

CAN_DATA_MAX = 64
DEFAULT_COMPRESSION = "none"  # measured in benchmarks/bench_log_read.py: zstd reads 2.5x slower
#: raw CAN frames and serial chunks: zstd by default. A CanFrame record is 114 bytes for ~8 bytes of
#: payload (the zero-padded 64-byte data field), so these chunks shrink ~10x and make up most of an
#: uncompressed run log; they are read rarely (debugging, re-decoding), signals stay uncompressed.
DEFAULT_RAW_COMPRESSION = "zstd"
DEFAULT_CHUNK_SIZE = 4 << 20  # bytes of uncompressed message records per chunk (upper bound)
FLUSH_INTERVAL = 0.5  # s of log time between forced chunk writes (crash safety)
RAW_KINDS = ("can", "serial")  # channel kinds written with the raw compression

#: ros2msg schema of one raw CAN frame (fixed size: uint8[64] so that CAN FD fits)::
#:
#:     float64 t          # s, time since start of the run
#:     uint32 id          # arbitration id
#:     bool is_extended   # 29-bit id
#:     bool is_rx         # True: received by the PC, False: sent by the PC
#:     uint8 dlc          # number of valid data bytes (0..64)
#:     uint8[64] data     # payload, zero padded
CAN_SCHEMA = (
    "float64 t\nuint32 id\nbool is_extended\nbool is_rx\nuint8 dlc\nuint8[64] data\n"
)
SERIAL_SCHEMA = "float64 t\nuint8[] data\n"
EVENT_SCHEMA = {
    "title": "epsrig.Event",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "s since start of the run"},
        "kind": {"type": "string", "description": "step, fault, abort, safe_state, ..."},
        "detail": {"type": "string"},
        "params": {"type": "object"},
    },
    "required": ["t", "kind"],
}


def topic_type(topic: str) -> str:
    """Schema type name of a signal channel: ``/signals_2`` → ``Signals2``."""
    words = [w for w in topic.replace("-", "_").split("/") if w]
    return "".join(w[:1].upper() + w[1:] for w in "_".join(words).split("_") if w) or "Signals"
