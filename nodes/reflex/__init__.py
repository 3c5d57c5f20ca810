"""The reflex arcs as pure functions of (state, sensor frame, parameters): stretch, Golgi,
reciprocal, delay, and their composition. No Zenoh, clock or Rerun here.
"""
