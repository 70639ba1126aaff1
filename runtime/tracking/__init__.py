"""Live visual odometry: a pose for every camera frame, corrected by the network's keyframes."""
