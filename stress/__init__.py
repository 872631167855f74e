"""The reliability suite: hostile and accidental input at full size (run by hand, see README)."""
