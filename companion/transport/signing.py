"""MAVLink 2 signing for the companion's links, re-exported from :mod:`flightcore.signing`.

The plant's signing gate shares it: one implementation of key, signer and verifier.
"""

from flightcore.signing import *  # noqa: F403 - the whole public API of flightcore.signing
from flightcore.signing import __all__  # noqa: F401
