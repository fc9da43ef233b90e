"""What a mission may do and when it must stop, as pure values and functions: its settings, phases and outcomes,
and the safety rules that judge a flown step and an offline run alike (no socket, no clock, no bridge)."""
