"""scarce's test suite (a package, so that shared helpers import as ``tests.helpers``)."""
