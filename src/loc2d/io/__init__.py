"""loc2d.io."""
