"""The CBF shield, importable where it always was: ``from tunnel_env.shield import CBFShield``.

The implementation lives in ``tunnel_env.safety`` (model, certificate, wrappers);
docs/shield.md states what it guarantees and what is measured.
"""

from tunnel_env.safety import INFO_KEYS, CBFShield, CBFShieldVector, ShieldFilter, ShieldParams

__all__ = ["CBFShield", "CBFShieldVector", "INFO_KEYS", "ShieldFilter", "ShieldParams"]
