"""navd/estimation/sim."""
