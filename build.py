#!/usr/bin/env python3
"""The project's one entry point: ``python build.py --help`` lists every verb.

A thin wrapper over :func:`tooling.cli.main` (installed as the ``hsv``
command by ``python -m pip install -e .``).  Run as a script, Python puts
this file's folder, the project root, first on ``sys.path``.
"""

import sys

from tooling.cli import main

if __name__ == "__main__":
    sys.exit(main())
