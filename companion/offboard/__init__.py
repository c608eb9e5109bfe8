"""Offboard control of PX4 vehicles: lifecycle state machine, state estimate, flight runner."""
