"""``python -m musclenet``: the ``musclenet`` command (``nodes/cli.py``), for when the console
script is not on ``PATH``. ``entry/`` is the top-level ``musclenet`` package itself (a
namespace package: no ``__init__.py``); the sub-packages come from ``protocol/``, ``plant/``
and ``nodes/`` (see pyproject.toml)."""
import sys

from musclenet.nodes.cli import main

sys.exit(main())
