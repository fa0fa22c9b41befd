"""Sensor calibration: Allan-variance noise constants, magnetometer hard/soft iron."""
