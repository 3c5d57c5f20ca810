"""The posture process: base reference lengths h(θ) and the 5 Hz joint-angle feedback.
"""
