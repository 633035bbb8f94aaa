"""What runs on a robot: the observation contract, the greedy hierarchy, the ONNX runtime.
Imports no simulator, env, training, teacher, stable-baselines3 or PyBullet (the runtime no torch)."""
