"""Sub-commands of the `longhot` console script (host-only)."""
