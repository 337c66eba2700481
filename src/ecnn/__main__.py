"""``python -m ecnn`` runs the command line."""

from ecnn.cli import main

raise SystemExit(main())
