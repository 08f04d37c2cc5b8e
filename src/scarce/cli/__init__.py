"""The ``scarce`` command line: parse, build the library's objects, call, print.

Commands register themselves on :data:`app` when their modules are imported.
"""

from scarce.cli import commands, experiments, study
from scarce.cli._app import app

__all__ = ["app", "commands", "experiments", "study"]
