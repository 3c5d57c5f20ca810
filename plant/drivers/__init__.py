"""Drivers other than the simulated Musashi: mock (mirrors commands), replay (a recorded run),
synthetic (scripted tension jumps).
"""
