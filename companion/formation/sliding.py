"""Sliding-mode building blocks of the AIFTSMC laws, re-exported from :mod:`flightcore.sliding`.

The plant's attitude AIFTSMC shares them.
"""

from flightcore.sliding import adapt_gain, dead_zone, sig, sig_smooth

__all__ = ["adapt_gain", "dead_zone", "sig", "sig_smooth"]
