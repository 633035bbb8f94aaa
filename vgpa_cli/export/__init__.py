"""A trained VGPA hierarchy for a robot: ONNX networks, `interface.json`, the shipped policy
(`vgpa export`). Reads `methods/`, `training/` and `db/`; only the CLI imports it."""

