"""vgpa: learning obstacle separation and harvesting of occluded strawberries (VGPA). Importing it
registers the harvest env with Gymnasium (it imports only `envs/`' registration and the version)."""

from __future__ import annotations

from vgpa_cli.envs import ENV_ID, register as _register
from vgpa_cli.version import __version__

_register()

__all__ = ["ENV_ID", "__version__"]
