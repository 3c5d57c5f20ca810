"""The limb process: one limb's reflex arcs on its own sensor frames, publishing its commands.
"""
