"""The pose stream: body frames, metric scale, the smoothed stream and its log."""
