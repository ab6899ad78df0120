"""`python -m passivelink` runs the CLI."""

from passivelink.cli.main import main

main()
