"""navd/model."""
