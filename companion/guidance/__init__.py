"""Guidance: APF obstacle shaping (eqs. 6-10), lawnmower coverage, leader path reference."""
