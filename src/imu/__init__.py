"""imu package."""
