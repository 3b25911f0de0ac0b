"""Flying a mission: the injected clock, the timed loop, phases, failsafes, status, summary."""
