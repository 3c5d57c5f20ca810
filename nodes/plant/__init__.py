"""The plant process: a driver served on Zenoh (tick loop, lockstep/realtime collection, command
gate, controller registry).
"""
