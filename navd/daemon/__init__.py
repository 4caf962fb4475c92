"""navd/daemon."""
