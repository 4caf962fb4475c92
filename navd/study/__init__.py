"""navd/study."""
