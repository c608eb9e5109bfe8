"""PX4 emulation for the SITL plant: commander, parameters, commands, setpoints, telemetry.

Everything here is protocol logic with an injected simulated time ``t_s``; no sockets, no
wall clock.  ``inner_loop.py`` (attitude controller) belongs to the dynamics helper.
"""
