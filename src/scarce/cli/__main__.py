"""``python -m scarce.cli``: the same as the ``scarce`` command."""

from scarce.cli import app

app()
