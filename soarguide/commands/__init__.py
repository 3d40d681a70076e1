"""One module per ``soarguide`` sub-command; ``cli.py`` wires them up."""
