"""Sweep points per second on one core, on two, and through Dask; the 10 000-sample study.

1. Points per second of the paper rig at physical fidelity (6 s simulated
   per point, the rig's ``simulation.duration_s``: motor, one-way contact,
   anti-aliasing filter, noisy A/D, encoder, amplifier limits; the metrics
   reduced in Rust), the contact stiffness varied over the points:
   ``forcectl.sim.sweep_points`` in process with one native thread, with
   two, and on a local Dask cluster (``LocalCluster(n_workers=2,
   threads_per_worker=1, processes=True)``, ``executor=client``; one native
   thread a chunk). The Dask time includes shipping the chunks (the cascade
   configurations and the reference) and the results; the cluster's start
   is not timed.
2. ``--study N`` (e.g. 10000): ``forcectl robust`` of the paper rig with N
   samples (stiffness ±30 %, motor gain ±10 %, motor pole ±20 %, position
   Kp ±20 %), run once from the command line in process and once with
   ``--scheduler`` on a local Dask cluster, the two JSON outputs compared
   (all but ``elapsed_s``) and both wall times printed. Each sample is two
   simulations (the rig's step and the small unsaturated step).

The machine is shared; nothing is asserted. Run from the repository root:

    .venv/bin/python benches/robust_points.py [--points 400] [--study 10000]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import forcectl
from _machine import cpu_name
from forcectl.sim import sweep_points

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "examples" / "paper-rig.toml"
VARY = ["contact.stiffness_n_per_mm=±30%", "motor.k_mm_per_s2_per_v=±10%", "motor.a_rad_s=±20%",
        "position_loop.kp_v_per_mm=±20%"]




def rate(rig: forcectl.Rig, points: list[dict[str, float]], **kw: object) -> float:
    t = time.perf_counter()
    sweep_points(rig, points, fidelity="physical", progress=False, **kw)  # type: ignore[arg-type]
    return len(points) / (time.perf_counter() - t)


def study(n: int, scheduler: str | None) -> tuple[float, dict[str, object]]:
    cmd = [sys.executable, "-m", "forcectl", "robust", str(RIG), "--samples", str(n), "--seed", "1", "--json", "--quiet"]
    for v in VARY:
        cmd += ["--vary", v]
    if scheduler:
        cmd += ["--scheduler", scheduler]
    t = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT).stdout
    wall = time.perf_counter() - t
    d = json.loads(out)
    d.pop("elapsed_s")
    return wall, d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=400, help="points per rate measurement (default 400)")
    ap.add_argument("--study", type=int, default=0, metavar="N", help="also the N-sample forcectl robust, in process and on Dask")
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    rig = forcectl.load_rig(RIG)
    ks = np.linspace(163.1, 302.9, args.points)
    points = [{"contact.stiffness_n_per_mm": float(k)} for k in ks]
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; "
          f"Python {platform.python_version()}, forcectl {forcectl.__version__}")
    print(f"paper rig, physical fidelity, {rig.simulation.duration_s:g} s simulated per point "
          f"({round(rig.simulation.duration_s / rig.servo_period_s)} servo ticks), {args.points} points")
    sweep_points(rig, points[:4], fidelity="physical", progress=False)  # warm up
    one = rate(rig, points, threads=1)
    two = rate(rig, points, threads=2)
    print(f"  in process, 1 thread:    {one:8.1f} points/s")
    print(f"  in process, 2 threads:   {two:8.1f} points/s  ({two / one:.2f}x one)")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        rate(rig, points[:8], executor=client)  # the workers import forcectl
        dask = rate(rig, points, executor=client)
        print(f"  Dask, 2 workers x 1:     {dask:8.1f} points/s  ({dask / one:.2f}x one, {dask / two:.2f}x two threads)")
        if args.study:
            wall_cli, a = study(args.study, None)
            print(f"forcectl robust, {args.study} samples ({2 * args.study} simulations), in process: {wall_cli:.1f} s wall")
            wall_dask, b = study(args.study, cluster.scheduler_address)
            print(f"forcectl robust, {args.study} samples, --scheduler (local Dask, 2 workers): {wall_dask:.1f} s wall")
            print(f"  identical JSON (but elapsed_s): {a == b}")
            print(f"  P(all specs) {a['all_specs']}")  # type: ignore[index]
            for s in a["specs"]:  # type: ignore[attr-defined]
                print(f"  {s['name']:<36} P = {s['probability']:.4f} {s['interval']}")


if __name__ == "__main__":
    main()
