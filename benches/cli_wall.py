"""Wall time of the commands users wait for: ``forcectl design`` and ``forcectl report``.

Each command is run as a user runs it (a fresh ``python -m forcectl``
process, imports included) on the paper's rig, once per tree given, the
trees interleaved round after round so that a drifting load hits them
alike; the median of the rounds is the figure, the ratio is against the
first tree (the peer: the code before the change, in the same run). With
``--hogs N``, N busy-looping processes run meanwhile (a loaded machine).
Before timing, the trees' ``design --json`` outputs are compared: the
numbers must be the same to the last digit.

Usage::

    .venv/bin/python benches/cli_wall.py --tree before=/tmp/before/python --tree after=python \\
        [--rounds 5] [--hogs 2] [--rig examples/paper-rig.toml] [--json out.json]

A tree is a folder holding the ``forcectl`` package (with its native
module), put first on ``PYTHONPATH``. Default: this checkout's ``python``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]

COMMANDS = {
    "design": ["design", "{rig}", "--quiet"],
    "report": ["report", "{rig}", "-o", "{out}", "--quiet"],
}


def _env(tree: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(tree).resolve())
    return env


def _run(tree: str, args: list[str]) -> tuple[float, subprocess.CompletedProcess[bytes]]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "forcectl", *args], env=_env(tree), cwd=ROOT, capture_output=True)
    return time.perf_counter() - t0, proc




def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tree", action="append", default=[], metavar="LABEL=PATH",
                   help="a tree to time (repeatable; the first is the peer the ratios are against)")
    p.add_argument("--rounds", type=int, default=5, help="rounds (default 5); the median is reported")
    p.add_argument("--hogs", type=int, default=0, help="busy-looping processes running meanwhile (default 0)")
    p.add_argument("--rig", default="examples/paper-rig.toml")
    p.add_argument("--commands", nargs="+", default=list(COMMANDS), choices=list(COMMANDS))
    p.add_argument("--json", help="write the results to this file")
    a = p.parse_args(argv)
    trees = [t.split("=", 1) if "=" in t else (t, t) for t in a.tree] or [("this", str(ROOT / "python"))]
    for label, path in trees:
        if not (Path(path) / "forcectl").is_dir():
            p.error(f"--tree {label}={path}: no forcectl package in that folder")

    # the same numbers first
    outs = {}
    for label, path in trees:
        _, proc = _run(path, ["design", a.rig, "--json", "--quiet"])
        if proc.returncode not in (0, 3):
            sys.stderr.write(proc.stderr.decode(errors="replace"))
            raise SystemExit(f"{label}: forcectl design failed with exit {proc.returncode}")
        outs[label] = proc.stdout
    same = len(set(outs.values())) == 1
    print(f"design --json identical across trees: {'yes' if same else 'NO'}")

    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.hogs)]
    times: dict[str, dict[str, list[float]]] = {c: {label: [] for label, _ in trees} for c in a.commands}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for _ in range(a.rounds):
                for cmd in a.commands:
                    for label, path in trees:
                        args = [s.format(rig=a.rig, out=os.path.join(tmp, f"{label}.html")) for s in COMMANDS[cmd]]
                        dt, proc = _run(path, args)
                        if proc.returncode not in (0, 3):
                            sys.stderr.write(proc.stderr.decode(errors="replace"))
                            raise SystemExit(f"{label}: forcectl {cmd} failed with exit {proc.returncode}")
                        times[cmd][label].append(dt)
    finally:
        for h in hogs:
            h.kill()
            h.wait()

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"machine: {cpu_name()}, {os.cpu_count()} logical CPUs; load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
          f"{a.hogs} hog(s); {a.rounds} rounds; python {platform.python_version()}")
    peer = trees[0][0]
    result: dict[str, object] = {"cpu": cpu_name(), "nproc": os.cpu_count(), "hogs": a.hogs, "rounds": a.rounds,
                                 "identical": same, "load": list(load), "times": times}
    print(f"{'command':8s} {'tree':10s} {'median s':>9s} {'min s':>7s} {'max s':>7s} {'vs ' + peer:>10s}")
    for cmd in a.commands:
        base = statistics.median(times[cmd][peer])
        for label, _ in trees:
            ts = times[cmd][label]
            med = statistics.median(ts)
            print(f"{cmd:8s} {label:10s} {med:9.2f} {min(ts):7.2f} {max(ts):7.2f} {base / med:9.2f}x")
    if a.json:
        Path(a.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
