"""``python -m dnarod`` runs the command line."""

from dnarod.cli import main

main()
