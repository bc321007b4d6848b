"""The in-house solver: one interior point over a stage structure (work in progress)."""
