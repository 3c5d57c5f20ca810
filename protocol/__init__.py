"""The wire contract between musclenet processes (and real drivers): keys, messages, codec."""
