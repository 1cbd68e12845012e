"""Fuzz the readers: damaged files of every format through read/data/segments/describe.

Writes a seeded corpus (``toolwatch.io._fuzz.corpus``) under ``--out`` and reads each file
in a long-lived child process (``toolwatch.io._fuzzrun.read_all``) with a time limit per
file and a 2 GiB address-space limit; prints per format how many files were read,
refused with the project's own error, crashed (any other exception), killed the reader
by a signal, or hung. Exit code 1 when there is any crash, signal or hang.

Run: ``make fuzz`` (10^5 files) or ``python benchmarks/fuzz_readers.py --files 2000``.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import shutil
import sys
import time
from pathlib import Path

from toolwatch.io._fuzz import KINDS, corpus
from toolwatch.io._fuzzrun import read_all

COLUMNS = ("ok", "refused", "crash", "signal", "hang")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=100_000, help="files in all")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--kinds", nargs="+", default=list(KINDS), choices=KINDS)
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds per file")
    parser.add_argument("--out", type=Path, default=Path("out/fuzz"))
    parser.add_argument("--batch", type=int, default=500,
                        help="files written to disk at a time (bounded disk use)")
    args = parser.parse_args(argv)
    per_kind = max(1, args.files // len(args.kinds))
    counts: dict[str, collections.Counter[str]] = {k: collections.Counter() for k in args.kinds}
    bad: list[dict[str, str]] = []
    t0 = time.perf_counter()
    cpu0 = os.times()
    args.out.mkdir(parents=True, exist_ok=True)
    for kind in args.kinds:
        folder = args.out / kind
        items = corpus(kind, per_kind, args.seed)
        done = 0
        while done < per_kind:
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
            names = []
            for _ in range(min(args.batch, per_kind - done)):
                name, body = next(items)
                (folder / name).write_bytes(body)
                names.append(folder / name)
            for res in read_all(names, timeout=args.timeout):
                counts[kind][res.outcome] += 1
                if res.outcome in ("crash", "signal", "hang"):
                    keep = args.out / "failures" / Path(res.path).name
                    keep.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(res.path, keep)
                    bad.append({"file": str(keep), "outcome": res.outcome,
                                "detail": res.detail})
            done += len(names)
        shutil.rmtree(folder, ignore_errors=True)
        print(f"{kind:6s} " + " ".join(f"{c}={counts[kind][c]}" for c in COLUMNS),
              flush=True)
    wall = time.perf_counter() - t0
    cpu1 = os.times()
    cpu = (cpu1.user - cpu0.user) + (cpu1.children_user - cpu0.children_user) + (
        cpu1.system - cpu0.system) + (cpu1.children_system - cpu0.children_system)
    total = collections.Counter[str]()
    for c in counts.values():
        total.update(c)
    print(f"| format | files | {' | '.join(COLUMNS)} |")
    print("|---|---|" + "---|" * len(COLUMNS))
    for kind in args.kinds:
        c = counts[kind]
        print(f"| {kind} | {sum(c.values())} | " + " | ".join(str(c[k]) for k in COLUMNS) + " |")
    print(f"| all | {sum(total.values())} | " + " | ".join(str(total[k]) for k in COLUMNS)
          + " |")
    print(f"{sum(total.values())} files in {wall:.0f} s wall, {cpu:.0f} s CPU "
          f"(load average {os.getloadavg()[0]:.2f})")
    for item in bad[:50]:
        print(json.dumps(item))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
