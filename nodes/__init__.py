"""musclenet's processes: ``plant/`` (the tick loop around a driver), ``limb/``, ``posture/``,
``scenario/``, ``record/``; ``reflex/`` (the pure arcs the limb runs); ``launch/`` (launcher,
demo, router); ``lab/`` (experiments, tuning, benchmarks); ``cli.py`` (the ``musclenet``
command)."""
