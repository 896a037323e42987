"""The ``hiwe`` subcommands that orchestrate the whole agent (``run``, ``plan``, ``tasks``); :mod:`hiwe.cli`
dispatches to them by name. Stage packages never import these modules."""
