"""loc2d.sets."""
