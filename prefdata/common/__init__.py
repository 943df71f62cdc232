"""What every layer shares: the project's error type, atomic writes, the command-line runner and
option types. It imports nothing of the project above it."""
