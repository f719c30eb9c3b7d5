"""The ground floor: data types, clocks, typed errors and the config-schema machinery.

It imports nothing else of the project (an import-linter contract in ``pyproject.toml``)."""
