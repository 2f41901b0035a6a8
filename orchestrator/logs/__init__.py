"""What a recorded run holds: its summary, checks, replay and inspection."""
