"""What every musclenet process shares: the node shell (session, token, info, events, status,
stop), inboxes, stop signals, the loop monitor.
"""
