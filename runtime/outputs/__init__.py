"""Pose outputs of live operation: MAVLink to a flight controller, a plain UDP JSON stream."""
