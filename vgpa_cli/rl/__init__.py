"""What the methods share of RL: the one adapter to stable-baselines3's internals and the
asymmetric actor-critic. Imports `policy/` and below; no method, no teacher."""
