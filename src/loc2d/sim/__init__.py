"""loc2d.sim."""
