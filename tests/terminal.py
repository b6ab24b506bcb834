"""Running the CLI on a real pseudo-terminal, as a person at a terminal would see it."""

from __future__ import annotations

import os
import pty
import subprocess
import sys


def run_on_terminal(args: list[str], columns: int = 100, lines: int = 40, timeout: float = 300) -> tuple[int, str]:
    """Run ``h4lo ARGS`` with stdout and stderr on a pseudo-terminal; its exit code and what it printed."""
    leader, follower = pty.openpty()
    env = {**os.environ, "COLUMNS": str(columns), "LINES": str(lines)}
    proc = subprocess.Popen([sys.executable, "-m", "h4lo.cli", *args], stdout=follower, stderr=follower,
                            stdin=subprocess.DEVNULL, env=env)
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=timeout)
    os.close(leader)
    return proc.returncode, b"".join(chunks).decode(errors="replace")
