"""vgpa: learning obstacle separation and harvesting of occluded strawberries (VGPA).

Importing the package imports nothing but its version, so that what runs on a robot
(`vgpa_cli.policy`, the ONNX runtime) loads without the simulator, Gymnasium or a learning
framework. Importing `vgpa_cli.envs` registers the harvest env with Gymnasium
(`vgpa/StrawberryHarvest-v0`)."""

from __future__ import annotations

from vgpa_cli.version import __version__

__all__ = ["__version__"]
