"""The wire contract between musclenet processes (and real drivers): keys, messages, codec,
errors, session options, stream order and filters; ``runtime/`` is the process shell every
node speaks it through."""
