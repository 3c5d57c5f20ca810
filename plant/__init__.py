"""The robot side, without any network: the driver interface (``driver.py``) and the registry
that builds a driver from ``--driver`` (``registry.py``); ``musashi/`` the simulated robot;
``drivers/`` the other drivers; ``conformance/`` what a driver author runs. The process that
serves a driver on Zenoh is ``nodes/plant``."""
