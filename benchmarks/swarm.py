"""The tick's controller compute for N vehicles, serial and in a per-vehicle process pool.

``python -m benchmarks swarm [ARGS]`` is ``groundstation bench swarm [ARGS]`` (the logic is
``groundstation.bench.swarm``; ``--help`` lists the options).
"""

from __future__ import annotations

import sys


def main() -> int:
    from groundstation.cli import app

    try:
        app(["bench", "swarm", *sys.argv[1:]], prog_name="python -m benchmarks swarm")
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
