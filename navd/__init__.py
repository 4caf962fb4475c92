"""navd: a navigation daemon for cars with low-cost sensors."""

__version__ = "0.1.0"
