"""One module per `go1-stl` subcommand. Modules import heavy libraries inside `run`, so that
`go1-stl --help` stays fast."""
