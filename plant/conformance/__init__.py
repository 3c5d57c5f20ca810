"""Everything a driver author runs: in-process driver checks, and the network probe of a running
plant.
"""
