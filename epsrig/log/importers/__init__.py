"""Import lab data (CSV, MDF4, MATLAB .mat) into an epsrig log, and export a log's signals to CSV.

Every importer produces columns (name, unit, float64 values) on one time base (an MDF4 file's
groups at other rates resampled onto it, see ``mdf``) and hands them to `write_log`, which writes a
normal epsrig log: signals on ``/signals``, metadata ``procedure = "import"``, ``source_file``,
``source_format``.  Validation happens before anything is written, and the log is written to a
temporary name and renamed at the end, so a failed import leaves no half file and never touches an
existing log unless ``force``.  Units: see ``units``.  CSV values in SI round-trip bit for bit
(import → export).
"""

from epsrig.log.importers.columns import Column, ImportResult, TimeBase, parse_maps
from epsrig.log.importers.csv_export import export_csv
from epsrig.log.importers.csv_file import read_csv
from epsrig.log.importers.mat import read_mat
from epsrig.log.importers.mdf import read_mdf
from epsrig.log.importers.to_log import import_file, write_log
from epsrig.log.importers.units import LAB_UNITS, unit_factor

__all__ = [
    "LAB_UNITS",
    "Column",
    "ImportResult",
    "TimeBase",
    "export_csv",
    "import_file",
    "parse_maps",
    "read_csv",
    "read_mat",
    "read_mdf",
    "unit_factor",
    "write_log",
]
