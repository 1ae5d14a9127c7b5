"""loc2d.sensors."""
