"""Async device adapters: MotionNode IMU, NMEA GNSS, CAN wheel-speed odometry.

``base`` holds the contract and the one reconnect loop (:class:`drivers.base.DeviceDriver`),
``registry`` maps configuration names to drivers and decoders; each device keeps only what
differs: its stream decoder (pure, the same live and in replay) and its open/read/close hooks.
"""
