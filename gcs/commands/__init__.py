"""One module per `gcs` subcommand; each exposes `register(subparsers)` setting `func(args) -> int`."""
