"""loc2d.estimation."""
