"""Starting networks: launch files, the supervisor, the demo, and a Zenoh router process.
"""
