"""Pure, deterministic estimation library (numpy only; no I/O, no clock)."""
