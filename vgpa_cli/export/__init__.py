"""A trained VGPA hierarchy for a robot: ONNX networks, their interface, the shipped policy.

- `networks`: π^H, π_push, π_grasp as ONNX graphs on unscaled inputs, checked against torch;
- `interface`: `interface.json` (observation, goal, action, rate, caps, termination tests),
  built from the code's constants and validated against `data/interface.schema.json`;
- `bundle`: `vgpa export` — the folder of networks, interface and README;
- `runtime`: the export run from its folder alone (`OnnxController`, the round trip);
- `ship`: the package-data folder of a shipped policy (`methods.vgpa.pretrained` reads it).

Downstream of agents, training and db (it reads runs and their figures); only the CLI
imports it.
"""
