"""Async device adapters: MotionNode IMU, NMEA GNSS, CAN wheel-speed odometry."""
