"""The MotionNode IMU's wire codec: frames, units, clocks, commands (standard library only, no I/O).

The protocol is described in ``PROTOCOL.md`` next to this file; the software
device lives in :mod:`emulators.motionnode`, the driver in :mod:`drivers.motionnode`.
"""
