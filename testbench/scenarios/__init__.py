"""The scenarios: the built-in TOML files (I, II, III) and their loader."""
