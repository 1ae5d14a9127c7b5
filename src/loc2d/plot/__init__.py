"""loc2d.plot."""
