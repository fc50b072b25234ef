"""The CBF shield: a certificate filter that keeps any policy's actions safe (docs/shield.md)."""

from tunnel_env.safety.model import ShieldParams, build_model
from tunnel_env.safety.wrappers import INFO_KEYS, CBFShield, CBFShieldVector, ShieldFilter

__all__ = ["CBFShield", "CBFShieldVector", "INFO_KEYS", "ShieldFilter", "ShieldParams", "build_model"]
