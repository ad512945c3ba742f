"""``python -m domadapt`` runs the CLI (used under ``torchrun``)."""

from .cli import main

main()
