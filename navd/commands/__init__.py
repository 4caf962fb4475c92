"""One module per `navd` sub-command; each exposes register(subparsers)."""
