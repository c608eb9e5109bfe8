"""MAVLink transport: codec (the only pymavlink encoder user), links, clocks."""
