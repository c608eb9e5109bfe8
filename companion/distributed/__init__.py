"""One companion per drone: the per-vehicle pilot and its flights."""
