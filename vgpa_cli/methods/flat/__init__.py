"""The flat baseline: one DDPG+HER policy for the whole harvest, its agent and loop. Builds on
VGPA's low-level learner (`methods/vgpa/paes`); imports no teacher."""
