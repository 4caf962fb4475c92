"""Software devices for tests, ``navd demo`` and development, one module per device.

``emulators.motionnode`` (IMU on a pty or TCP, Motion SDK or legacy serial), ``emulators.nmea``
(GNSS receiver on a pty), ``emulators.can`` (wheel speeds on a python-can bus); each exports
``Emulator`` with ``start()`` / ``stop()`` and fault injection.  ``imu_sources`` is what the
IMU measures; ``motionnode_wire`` and ``byte_faults`` are its encoding and byte damage.
"""
