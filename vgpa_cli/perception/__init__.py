"""Camera perception (docs/design.md §4): detectors, back-projection, the ROI, the camera's
self-calibration. Knows nothing of RL: imports only `sim/` (camera frames), `config` and
`scenarios/`."""
