"""The MotionNode IMU's wire protocol (no I/O) and a software emulator of the device."""
