"""HAC, the two-level Hierarchical Actor-Critic baseline (Levy et al.): the agent and its loop.
Imports no other method and no teacher."""
