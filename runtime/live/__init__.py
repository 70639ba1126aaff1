"""Live operation: per-frame tracking, pose streaming, the realtime loop."""
