"""Distributed leader-follower formation control (the paper's AIFTSMC)."""
