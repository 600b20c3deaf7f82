"""How long `safetrack run` (the built-in default) takes on a fresh install — numba compiling
every kernel into an empty cache — and warm (the cache filled), as a user sees it: the whole
command, interpreter start included.

    python benchmarks/first_run.py [--warm 3]

The cold run uses an empty NUMBA_CACHE_DIR (a fresh install's state); warm runs reuse it.
Prints the cold time, the cold time with the parallel compile turned off
(``SAFETRACK_COMPILE_AHEAD=0``: every kernel compiled in turn by the run, in a second empty
cache) and the median of the warm ones.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from safetrack.precompile import SWITCH


def timed_run(cache: str, out: str, ahead: bool = True) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache, "SAFETRACK_COMPILE_AHEAD": "1" if ahead else "0"}
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "safetrack.cli", "run", "--out", out],
        check=True,
        env=env,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warm", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        cold = timed_run(cache, out)
        warm = [timed_run(cache, out) for _ in range(args.warm)]
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        one_core = timed_run(cache, out, ahead=False)
    print(f"first run (empty numba cache), compiling on two cores: {cold:.1f} s")
    print(f"first run, {SWITCH}=0 (one core, as before session 15): {one_core:.1f} s")
    print(f"warm run, median of {args.warm}: {statistics.median(warm):.1f} s")


if __name__ == "__main__":
    main()
