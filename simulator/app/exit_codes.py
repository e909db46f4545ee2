"""Exit codes of a signal's end, shared by the console script's entry and the commands that report it
(a module of its own: the entry imports nothing heavy before its handlers are set)."""

import signal

INTERRUPTED = 128 + signal.SIGINT  # Ctrl-C: 130
TERMINATED = 128 + signal.SIGTERM  # 143
