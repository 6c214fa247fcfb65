"""The embedded simulator: world, vehicle, multirotor, gimbal, renderer, lasers, runner."""
