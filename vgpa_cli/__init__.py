"""vgpa: learning obstacle separation and harvesting of occluded strawberries (VGPA)."""

from __future__ import annotations

__version__ = "0.1.0"

from vgpa_cli.envs import ENV_ID, register as _register

_register()

__all__ = ["ENV_ID", "__version__"]
