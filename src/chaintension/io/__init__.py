"""Data in and out: sensor layouts and tables, safe output files, netCDF writing.

Layer 2. :mod:`.layout` lays sensors out on the loop; :mod:`.sensor_table` reads and
writes sensor tables (CSV or Parquet, whole or block by block; :mod:`.csvscan` checks a CSV
file's lines first); :mod:`.sensors` synthesizes sensor data from simulations;
:mod:`.plausibility` checks readings against the configured conveyor; :mod:`.output`
makes every output file safe (checked before the work, written under a unique partial
name, renamed when complete, one writer per path); :mod:`.ncappend` writes results as
compressed, chunked netCDF, whole or appending blocks of samples (behind the block-wise
simulation and estimate writers). The
result layouts stay with their producers (:mod:`chaintension.simulation.run`,
:mod:`chaintension.observe.estimator`), which know their variables.
"""

from .csvscan import CsvLayout, scan_csv
from .layout import SensorLayout, equal_interval_layout, equal_interval_points, layout_from_config
from .ncappend import TimeAppender, nc_encoding, write_netcdf
from .output import AtomicOutput, check_folder, check_output, write_atomic, write_figure
from .plausibility import ReadingLimits, check_readings, reading_limits, screen_readings
from .sensor_table import (
    SPEED_COLUMNS,
    TORQUE_COLUMNS,
    SensorData,
    SensorTableWriter,
    read_sensor_table,
    sensor_data_from_frame,
    write_sensor_table,
)
from .sensors import synthesize, synthesize_blocks

__all__ = ["SPEED_COLUMNS", "TORQUE_COLUMNS", "AtomicOutput", "CsvLayout", "ReadingLimits",
           "SensorData", "SensorLayout", "SensorTableWriter", "TimeAppender",
           "check_folder", "check_output", "check_readings", "equal_interval_layout",
           "equal_interval_points", "layout_from_config", "nc_encoding", "reading_limits",
           "read_sensor_table", "scan_csv", "screen_readings", "sensor_data_from_frame",
           "synthesize", "synthesize_blocks", "write_atomic", "write_figure",
           "write_netcdf", "write_sensor_table"]
