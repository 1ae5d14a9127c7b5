"""loc2d.experiments."""
