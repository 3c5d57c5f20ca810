"""``musclenet experiment``: the paper's four experiments as scenarios, their metrics and the
report.
"""
