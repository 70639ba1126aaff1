"""Frame sources: recorded input (images, video, TUM, EuRoC) and live cameras (V4L2, DepthAI)."""
