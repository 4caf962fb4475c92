"""Converters from datasets and device logs to navd's MCAP layout."""
