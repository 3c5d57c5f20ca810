"""The simulated robot: the MuJoCo driver, its MJCF and generator, the muscle table, elastic law,
motor model and disturbances.
"""
