"""Keyframe work: the SLAM pipeline behind the frame loop, its process, protocol and job."""
