"""What the record shows: Table I, figures, the README's headline, the results page. Reads
`db/` (and names from `evaluation/`, `training/`); nothing imports it but `cli/`."""
