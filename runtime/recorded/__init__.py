"""Recorded runs: a recording through the SLAM pipeline, in this process."""
