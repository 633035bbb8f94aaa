"""VGPA (the paper's method, Algorithm 1): the loop, the episode, DIOL, PAES, vision guidance, the
curriculum, the agent's build and loaders. Imports no other method and no teacher."""
