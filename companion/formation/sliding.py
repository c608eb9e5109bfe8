"""Sliding-mode building blocks of the AIFTSMC laws: re-exported from :mod:`flightcore.sliding`,
which the plant's attitude AIFTSMC shares."""

from flightcore.sliding import adapt_gain, dead_zone, sig, sig_smooth

__all__ = ["adapt_gain", "dead_zone", "sig", "sig_smooth"]
