"""Rerun recordings (.rrd) of simulations, optimisations and measurements, to open later with `rerun FILE.rrd`.

All rerun code of the project lives here. Every file gets its own explicit `rr.RecordingStream`
(never the global one), a stored blueprint (the layout the viewer opens with), and whole series
logged column-wise with `send_columns`. Files are written to a temporary name beside the target
and renamed when complete, so a failed recording leaves nothing half-written. Nothing opens a
viewer unless `spawn=True`.

API: `record_simulation`, `record_optimization`, `record_measurement` (each returns the path
written; bad input raises InputError before anything is written, a failed write RecordingError),
`check_path` (the early path check the CLI uses), `open_viewer`, and `RecordingReader` /
`read_series`, which read a file back with rerun's own reader (`rerun.chunk.RrdReader`).
Timelines: `sim_time` (simulations, s), `generation` (optimisations), `designs` (sweeps: the
designs run), `time` (measurements, s), `top_speed_rpm` (safe-speed envelopes, `record_envelope`).
"""

from twin.recording.files import (APP_ID, GEN_TIMELINE, MEAS_TIMELINE, SIM_TIMELINE, SWEEP_TIMELINE, RecordingError,
                                  check_path, open_viewer)
from twin.recording.envelope import ENVELOPE_TIMELINE, record_envelope
from twin.recording.measurement import record_measurement
from twin.recording.optimization import record_optimization
from twin.recording.reader import RecordingReader, read_series
from twin.recording.simulation import record_simulation

__all__ = ["APP_ID", "ENVELOPE_TIMELINE", "GEN_TIMELINE", "MEAS_TIMELINE", "SIM_TIMELINE", "SWEEP_TIMELINE", "RecordingError",
           "RecordingReader",
           "check_path", "open_viewer", "read_series", "record_envelope", "record_measurement", "record_optimization",
           "record_simulation"]
