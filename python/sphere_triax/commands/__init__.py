"""The verbs of the command line (cli.py parses the options and calls them)."""
