"""Private helpers shared by both packages (not part of the environment's API)."""
