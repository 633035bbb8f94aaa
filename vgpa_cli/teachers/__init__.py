"""Scripted controllers, experts, the privileged oracle and teacher, the baselines: they may read
the true world, so only training-time imitation and `evaluation/` (and the CLI) import them."""
