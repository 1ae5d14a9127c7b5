"""loc2d.features."""
