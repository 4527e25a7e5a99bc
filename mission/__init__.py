"""The application layer: mission state machine, failsafes, mission log, telemetry, runner and the CLI (the only
place where fieldste, drivers and sim meet)."""
