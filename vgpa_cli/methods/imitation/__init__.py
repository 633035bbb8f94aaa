"""Learning from a teacher (named methods only, never `vgpa`): BC, DAgger, DDPGfD demonstrations,
the push bench's fine-tuning arms, the methods' `LowLevelStart`. May import `teachers/` and `methods/vgpa/`."""
