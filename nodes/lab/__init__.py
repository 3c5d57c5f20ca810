"""The lab: experiments, tuning and benchmarks, off the real-time path (they start networks, they
are not part of one).
"""
