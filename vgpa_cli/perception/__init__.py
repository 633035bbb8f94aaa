"""Camera perception (DESIGN §4): detectors, back-projection, the ROI, the camera's self-calibration.
Knows nothing of RL: imports only `sim/` (camera frames), `config` and `scenarios/`."""
