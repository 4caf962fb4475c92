"""navd/estimation/filters."""
