"""The harness every method trains in: settings, the method registry, what a run trains on, the
loops' contract, checkpoints, the runner, sweeps. Imports `envs/`, `db/` and below — never a
method's code (the registry names methods by dotted path) and never a teacher."""
