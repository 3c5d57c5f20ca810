"""``musclenet tune``: Optuna search of reflex parameters for an experiment metric, and its report.
"""
