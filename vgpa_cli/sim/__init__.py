"""The PyBullet world (docs/design.md §2): world, fruit on peduncles, the cup, the camera, the
judge of a trial, domain shifts. Knows nothing of RL or perception: imports only `config` and
`scenarios/`."""
