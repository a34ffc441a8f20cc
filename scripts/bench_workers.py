"""The warm benchmark worker both interleaving benchmarks drive (`bench_engine.py`,
`bench_training.py`): a long-lived process answering one JSON line per request line.

Parent side: ``PipeWorker(argv, env)`` starts it and reads its first line (``info``, e.g. its
thread count); ``ask("time 5")`` sends a request and returns the reply; ``close()`` sends
``quit``. Worker side: `reply` writes one JSON line.
"""

from __future__ import annotations

import json
import subprocess
import sys


class PipeWorker:
    def __init__(self, argv: list[str], env: dict[str, str] | None = None):
        self.proc = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, text=True
        )
        self.info = self.ask(None)  # the worker's first line: it is set up and warm

    def ask(self, line: str | None) -> dict:
        if line is not None:
            self.proc.stdin.write(line + "\n")
            self.proc.stdin.flush()
        out = self.proc.stdout.readline()
        if not out:
            raise SystemExit(f"benchmark worker died (exit {self.proc.wait()})")
        return json.loads(out)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.close()
        self.proc.wait()


def reply(obj: dict) -> None:
    """Worker side: one JSON line to the parent."""
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()
