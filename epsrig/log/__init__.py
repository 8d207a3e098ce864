"""The epsrig run log: one MCAP file per run, written and read only through this package.

* ``records``: MCAP record encodings (magic, opcodes, strings, maps, summary and footer).
* ``ros2msg``: flat ros2msg schemas as numpy dtypes (the fixed-stride view of a chunk).
* ``schema``: what the epsrig channels carry (signals, raw CAN, raw serial, events) and the defaults.
* ``metadata``: run metadata values (JSON strings) and the provenance the writer adds.
* ``chunk_writer`` / ``writer``: the realtime writer, one pending chunk per channel, flushed at
  least every 0.5 s of log time so a killed writer loses at most that much.
* ``scan`` / ``reader``: the truncation-tolerant reader (scans from the first byte); ``notes``:
  how it says a truncated log on stderr.
* ``importers``: CSV, MDF4 and MATLAB files into a log, a log's signals out to CSV.

The format is described in docs/reference/log-format.md.
"""

from epsrig.log.metadata import git_commit
from epsrig.log.reader import LogReader
from epsrig.log.ros2msg import parse_ros2msg, payload_dtype, record_dtype, ros2_field_names
from epsrig.log.schema import (
    CAN_DATA_MAX,
    CAN_SCHEMA,
    DEFAULT_CHUNK_SIZE,
    DEFAULT_COMPRESSION,
    DEFAULT_RAW_COMPRESSION,
    EVENT_SCHEMA,
    FLUSH_INTERVAL,
    SERIAL_SCHEMA,
)
from epsrig.log.writer import LogWriter

__all__ = [
    "CAN_DATA_MAX",
    "CAN_SCHEMA",
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_COMPRESSION",
    "DEFAULT_RAW_COMPRESSION",
    "EVENT_SCHEMA",
    "FLUSH_INTERVAL",
    "SERIAL_SCHEMA",
    "LogReader",
    "LogWriter",
    "git_commit",
    "parse_ros2msg",
    "payload_dtype",
    "record_dtype",
    "ros2_field_names",
]
