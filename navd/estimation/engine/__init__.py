"""navd/estimation/engine."""
