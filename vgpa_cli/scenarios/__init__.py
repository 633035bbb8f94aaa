"""Scenario documents: schema, model, generator, io, the ladder's families. Imports only `config`
and `errors`; everything above reads scenes from here."""
