"""The scenario process: a scenario file played into the network, the run traced and summarised.
"""
