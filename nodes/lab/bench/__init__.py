"""``musclenet bench``: latency, lockstep speed, scaling, per-stage costs and the realtime soak.
"""
