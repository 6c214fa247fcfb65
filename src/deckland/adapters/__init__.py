"""Flight stacks and sensors outside the simulator (MAVLink, video, logs)."""
