"""The ``torsion`` command line: parses arguments and calls the layers below it."""
