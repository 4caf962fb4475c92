"""Sensor analysis: Allan variance, frame statistics, calibration, pre-filters, events."""
