"""Run folders: the MAVLink telemetry log, the control CSV, summary.json."""
