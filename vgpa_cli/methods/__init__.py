"""One folder per method: `vgpa/` (Algorithm 1, DIOL, PAES, vision guidance), `hac/`, `flat/`,
`imitation/` (BC, DAgger, demonstrations, fine-tuning). May import `training/`, `evaluation/` and below."""
