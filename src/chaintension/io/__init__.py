"""Data in and out: sensor layouts and tables, and appending to netCDF along time.

Layer 2. :mod:`.sensors` reads and writes sensor tables (CSV or Parquet) and lays sensors
out on the loop; :mod:`.ncappend` appends blocks of samples to a netCDF file (behind the
block-wise simulation and estimate writers). The result layouts stay with their producers
(:mod:`chaintension.simulation.run`, :mod:`chaintension.observe.estimator`), which know
their variables.
"""

from .ncappend import TimeAppender
from .sensors import (
    SPEED_COLUMNS,
    TORQUE_COLUMNS,
    SensorData,
    SensorLayout,
    equal_interval_layout,
    equal_interval_points,
    layout_from_config,
    read_sensor_table,
    sensor_data_from_frame,
    synthesize,
    write_sensor_table,
)

__all__ = ["SPEED_COLUMNS", "TORQUE_COLUMNS", "SensorData", "SensorLayout", "TimeAppender",
           "equal_interval_layout", "equal_interval_points", "layout_from_config",
           "read_sensor_table", "sensor_data_from_frame", "synthesize", "write_sensor_table"]
