"""In-process flight: `companion sim` against the sim_bridge plant, no MAVLink (`.runner`)."""
