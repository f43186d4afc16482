"""The virtual PMAC's CPU in real time, and the lockstep run's speed (issue 14).

Real time: ``forcectl virtual-pmac RIG`` runs as its own process (its first
stdout line is its pty) and ``forcectl run RIG --port PTY --no-compare
--controller C`` runs the constant-force experiment against it as a user
would, at the rig's baud (the server paces the link at it). The force
loop's stretch of the run is taken from the run's own progress lines on
stderr (``force loop ...`` when it starts, ``retracting ...`` / ``TRIP`` /
``STOP`` when it ends; the only difference from ``--quiet`` is that one
status line a second), and the CPU of both processes is read from /proc at
those two moments: the process total from ``/proc/PID/stat`` (utime + stime,
dead threads included, 10 ms ticks) and each thread's from
``/proc/PID/task/TID/sched`` (``se.sum_exec_runtime``, ns). The peer is the
same server idle (the run over, the motor killed as the run left it) for
the same wall time, measured right after. Whole-life CPU of both processes
comes from ``os.wait4``.

Lockstep (``--lockstep``): ``forcectl run RIG --lockstep --no-compare
--controller C`` (the virtual PMAC in the run's process, on virtual time),
its total wall and the wall of its loop phase (the same progress lines),
against the experiment's length (the target: >= 50x real time).

``--profile``: one more run per controller with the virtual PMAC's process
(real time) and the lockstep run's process under cProfile, every thread
profiled (the server's work is in its threads), top 15 by tottime.

Measured, never asserted. Usage::

    PYTHONPATH=python .venv/bin/python benches/vpmac_cpu.py [--runs 3] [--controller pmac|host|both]
        [--lockstep] [--profile] [--json FILE] [--tree NAME=DIR ...] [--pythonpath DIR]

``--tree NAME=DIR`` (repeatable) measures the python/ tree DIR (its
PYTHONPATH for both processes); two or more are run interleaved, run by run,
so that they see the same load. ``--pythonpath DIR`` is ``--tree DIR=DIR``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from _machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "examples" / "paper-rig.toml"
PY = sys.executable
CLK_TCK = os.sysconf("SC_CLK_TCK")
LOOP_START = re.compile(r"force loop.*?: (\d+) cycles of ([0-9.]+) ms")
LOOP_END = ("retracting", "TRIP", "STOP", "stopping")
WAITS = {"<built-in method time.sleep>", "<built-in method select.select>", "<method 'acquire' of '_thread.lock' objects>",
         "<method 'acquire' of '_thread.RLock' objects>"}  # left out of a profile's table: blocking, not work
SETTLE_S = 0.5  # after the server's banner, before the host connects


# -- /proc ------------------------------------------------------------------


@dataclass
class Snap:
    """CPU of one process at one moment."""

    t: float  # monotonic, s
    total_s: float  # utime + stime of the process (its dead threads included), s
    threads: dict[int, float] = field(default_factory=dict)  # tid -> se.sum_exec_runtime, s


def snap(pid: int) -> Snap:
    """Read the CPU a live process and each of its threads have used."""
    t = time.monotonic()
    with open(f"/proc/{pid}/stat") as f:
        rest = f.read().rsplit(")", 1)[1].split()
    total = (int(rest[11]) + int(rest[12])) / CLK_TCK  # fields 14, 15: utime, stime
    threads: dict[int, float] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/sched") as f:
                for line in f:
                    if line.startswith("se.sum_exec_runtime"):
                        threads[int(tid)] = float(line.split(":")[1]) / 1e3  # ms -> s
                        break
        except OSError:  # the thread ended meanwhile
            pass
    return Snap(t, total, threads)


def window(a: Snap, b: Snap) -> dict[str, Any]:
    """CPU between two snapshots: seconds (the threads', ns), the share of one core, each thread's (by tid order).

    A thread started in the window counts from 0; one that ended in it is
    lost from ``cpu_s`` but not from ``stat_cpu_s`` (the process total, 10 ms ticks).
    """
    wall = b.t - a.t
    by_thread = [b.threads[tid] - a.threads.get(tid, 0.0) for tid in sorted(b.threads)]
    cpu = sum(by_thread)
    return {"wall_s": wall, "cpu_s": cpu, "core_pct": 100 * cpu / wall, "threads_cpu_s": [round(x, 4) for x in by_thread],
            "stat_cpu_s": b.total_s - a.total_s, "threads_ended": len(set(a.threads) - set(b.threads))}


def reap(p: subprocess.Popen[str]) -> tuple[int, float]:
    """Wait for a child; its exit code and the CPU of its whole life, s (``os.wait4``)."""
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    return p.returncode, ru.ru_utime + ru.ru_stime


# -- one run -------------------------------------------------------------------


def _env(tree: str | None) -> dict[str, str]:
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = tree
    return env


def _forcectl(profile: str | None, timer: str = "cpu") -> list[str]:
    """The command that runs ``forcectl``, under this script's profiler when ``profile`` is a file."""
    if profile is None:
        return [PY, "-m", "forcectl"]
    return [PY, str(Path(__file__).resolve()), "--profiled-child", profile, timer]


def _loop_phase(stderr: IO[str], pids: list[int]) -> dict[str, Any]:
    """Read a run's progress until it exits; snapshots of ``pids`` when its loop starts and ends."""
    out: dict[str, Any] = {"lines": []}
    for line in stderr:
        out["lines"].append(line.rstrip())
        m = LOOP_START.match(line)
        if m and "start" not in out:
            out["start"] = [snap(p) for p in pids]
            out["experiment_s"] = int(m.group(1)) * float(m.group(2)) / 1e3
        elif "start" in out and "end" not in out and line.startswith(LOOP_END):
            out["end"] = [snap(p) for p in pids]
    return out


def _sets(sets: list[str]) -> list[str]:
    return [a for kv in sets for a in ("--set", kv)]


def realtime_run(tree: str | None, controller: str, rig: Path, servo_s: float, sets: list[str],
                 profile: str | None = None) -> dict[str, Any]:
    """One real-time run against a virtual PMAC in its own process, and that server idle after it."""
    env = _env(tree)
    vp = subprocess.Popen([*_forcectl(profile, "wall"), "virtual-pmac", str(rig), *_sets(sets)], stdout=subprocess.PIPE,
                          stderr=subprocess.DEVNULL, text=True, env=env, cwd=ROOT)
    assert vp.stdout is not None
    pty = vp.stdout.readline().strip()
    banner = vp.stdout.readline().strip()
    time.sleep(SETTLE_S)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.monotonic()
            host = subprocess.Popen([PY, "-m", "forcectl", "run", str(rig), "--port", pty, "--run-dir", f"{tmp}/run",
                                     "--no-compare", "--controller", controller, *_sets(sets)],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
            assert host.stderr is not None
            phase = _loop_phase(host.stderr, [vp.pid, host.pid])
            rc, host_life_cpu = reap(host)
            run_wall = time.monotonic() - t0
            try:
                summary = json.loads(Path(tmp, "run", "summary.json").read_text())
            except (OSError, ValueError):
                summary = {}
    except BaseException:
        vp.kill()
        raise
    res: dict[str, Any] = {"controller": controller, "banner": banner, "exit_code": rc, "run_wall_s": run_wall,
                           "host_life_cpu_s": host_life_cpu, "timing": summary.get("timing"),
                           "message": summary.get("message")}
    if "start" in phase and "end" in phase:
        (v0, h0), (v1, h1) = phase["start"], phase["end"]
        res["experiment_s"] = phase["experiment_s"]
        res["vpmac_loop"] = window(v0, v1)
        res["host_loop"] = window(h0, h1)
        idle0 = snap(vp.pid)
        time.sleep(res["vpmac_loop"]["wall_s"])
        res["vpmac_idle"] = window(idle0, snap(vp.pid))
        for k in ("vpmac_loop", "vpmac_idle", "host_loop"):
            res[k]["cpu_us_per_tick"] = 1e6 * res[k]["cpu_s"] / (res[k]["wall_s"] / servo_s)
    else:
        res["stderr_tail"] = phase["lines"][-5:]
    vp.send_signal(signal.SIGINT)
    _, res["vpmac_life_cpu_s"] = reap(vp)
    return res


def lockstep_run(tree: str | None, controller: str, rig: Path, sets: list[str], profile: str | None = None) -> dict[str, Any]:
    """One lockstep run (the virtual PMAC in the run's process, virtual time): wall, loop wall, CPU."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        host = subprocess.Popen([*_forcectl(profile), "run", str(rig), "--lockstep", "--run-dir", f"{tmp}/run",
                                 "--no-compare", "--controller", controller, *_sets(sets)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=_env(tree), cwd=ROOT)
        assert host.stderr is not None
        phase = _loop_phase(host.stderr, [host.pid])
        rc, life_cpu = reap(host)
        wall = time.monotonic() - t0
    res: dict[str, Any] = {"controller": controller, "exit_code": rc, "run_wall_s": wall, "life_cpu_s": life_cpu}
    if "start" in phase and "end" in phase:
        w = window(phase["start"][0], phase["end"][0])
        res.update(experiment_s=phase["experiment_s"], loop=w, x_real_time=phase["experiment_s"] / w["wall_s"])
    else:
        res["stderr_tail"] = phase["lines"][-5:]
    return res


# -- the profile -------------------------------------------------------------------


def profiled_child(out: str, timer: str, argv: list[str]) -> int:
    """Run ``forcectl ARGV`` with every thread under cProfile; the merged stats to ``out`` (and its wall).

    ``timer`` "cpu": each thread's CPU time (``time.thread_time``, a system
    call an event: too slow for a server that must keep real time); "wall":
    cProfile's own clock, its waits (sleep, select, locks) left out when printed.
    """
    import cProfile
    import pstats
    import threading

    profs: list[cProfile.Profile] = []
    run = threading.Thread.run

    def profiled(self: threading.Thread) -> None:
        p = (cProfile.Profile(time.thread_time) if timer == "cpu" else cProfile.Profile())
        profs.append(p)
        p.runcall(run, self)

    threading.Thread.run = profiled  # type: ignore[method-assign]
    from forcectl.cli import main

    t0 = time.monotonic()
    p = (cProfile.Profile(time.thread_time) if timer == "cpu" else cProfile.Profile())
    profs.append(p)
    try:
        return int(p.runcall(main, argv))
    finally:
        stats = pstats.Stats(*profs)
        stats.dump_stats(out)
        Path(out + ".wall").write_text(f"{time.monotonic() - t0}\n")


def print_profile(path: str, ticks: float, title: str, top: int = 15) -> list[dict[str, Any]]:
    """The top functions by own time (waits left out), per servo tick of ``ticks``."""
    import pstats

    stats = pstats.Stats(path)
    raw = {k: v for k, v in stats.stats.items() if k[2] not in WAITS}  # type: ignore[attr-defined]
    rows = sorted(raw.items(), key=lambda kv: -kv[1][2])[:top]
    total = sum(v[2] for v in raw.values())
    print(f"\n{title}\n  own time of all functions but waits {total:.2f} s under cProfile (its overhead in), "
          f"{1e6 * total / ticks:.1f} us a tick of {ticks:.0f}; top {top} by tottime")
    print(f"  {'tottime s':>9} {'share':>6} {'us/tick':>8} {'calls/tick':>10}  function")
    out = []
    for (file, line, name), (_cc, nc, tt, ct, _callers) in rows:
        where = f"{Path(file).parent.name}/{Path(file).name}:{line}({name})" if line else name
        print(f"  {tt:9.3f} {100 * tt / total:5.1f}% {1e6 * tt / ticks:8.2f} {nc / ticks:10.3f}  {where}")
        out.append({"function": where, "tottime_s": tt, "cumtime_s": ct, "ncalls": nc, "us_per_tick": 1e6 * tt / ticks})
    by_file: dict[str, float] = {}
    for (file, _line, _name), v in raw.items():
        key = "built-in and native" if file == "~" else f"{Path(file).parent.name}/{Path(file).name}"
        by_file[key] = by_file.get(key, 0.0) + v[2]
    print("  by file: " + ", ".join(f"{k} {100 * t / total:.0f}%" for k, t in sorted(by_file.items(), key=lambda kv: -kv[1])[:8]))
    return out


# -- the tables -------------------------------------------------------------------


def _med(rs: list[dict[str, Any]], *keys: str) -> float:
    vals = []
    for r in rs:
        v: Any = r
        for k in keys:
            v = v.get(k) if isinstance(v, dict) else None
        if isinstance(v, int | float):
            vals.append(float(v))
    return statistics.median(vals) if vals else float("nan")


def _head(key: str, ok: list[dict[str, Any]]) -> str:
    tree, ctl = key.split("/")
    return f"  {tree:<10} {ctl:<7} {len(ok):>4}  "


def _exits(rs: list[dict[str, Any]]) -> str:
    return ",".join(str(r["exit_code"]) for r in rs)


def print_realtime(results: dict[str, list[dict[str, Any]]], servo_s: float) -> None:
    print(f"\nreal time: CPU per wall second (% of one core) and per servo tick ({servo_s * 1e6:.1f} us), median of runs")
    print(f"  {'tree':<10} {'loop on':<7} {'runs':>4}  {'vPMAC loop':>10} {'us/tick':>7}  {'vPMAC idle':>10} {'us/tick':>7}"
          f"  {'host loop':>9}  {'loop wall':>9}  {'host life':>9} {'vPMAC life':>10}  exit")
    for key, rs in results.items():
        ok = [r for r in rs if "vpmac_loop" in r]
        print(f"{_head(key, ok)}{_med(ok, 'vpmac_loop', 'core_pct'):9.2f}% "
              f"{_med(ok, 'vpmac_loop', 'cpu_us_per_tick'):7.1f}  {_med(ok, 'vpmac_idle', 'core_pct'):9.2f}% "
              f"{_med(ok, 'vpmac_idle', 'cpu_us_per_tick'):7.1f}  {_med(ok, 'host_loop', 'core_pct'):8.2f}%  "
              f"{_med(ok, 'vpmac_loop', 'wall_s'):8.2f}s  {_med(rs, 'host_life_cpu_s'):8.2f}s {_med(rs, 'vpmac_life_cpu_s'):9.2f}s  {_exits(rs)}")
        for r in rs:
            if "vpmac_loop" in r:
                t = r.get("timing") or {}
                print(f"      run: vPMAC loop {r['vpmac_loop']['core_pct']:6.2f}% (threads by tid, s: "
                      f"{r['vpmac_loop']['threads_cpu_s']}), idle {r['vpmac_idle']['core_pct']:6.2f}%, host "
                      f"{r['host_loop']['core_pct']:6.2f}%; {t.get('misses', '?')} missed of {t.get('cycles', '?')}")
            else:
                print(f"      run without a loop phase: exit {r['exit_code']}: {r.get('stderr_tail')}")


def print_lockstep(results: dict[str, list[dict[str, Any]]]) -> None:
    print("\nlockstep: wall of the run and of its force loop, median of runs")
    print(f"  {'tree':<10} {'loop on':<7} {'runs':>4}  {'experiment':>10}  {'loop wall':>9} {'x real time':>11} "
          f"{'loop CPU':>8}  {'run wall':>8} {'run CPU':>7}  exit")
    for key, rs in results.items():
        ok = [r for r in rs if "loop" in r]
        print(f"{_head(key, ok)}{_med(ok, 'experiment_s'):9.2f}s  {1e3 * _med(ok, 'loop', 'wall_s'):7.0f}ms "
              f"{_med(ok, 'x_real_time'):10.1f}x {1e3 * _med(ok, 'loop', 'cpu_s'):6.0f}ms  {_med(rs, 'run_wall_s'):7.2f}s "
              f"{_med(rs, 'life_cpu_s'):6.2f}s  {_exits(rs)}")


def _machine() -> dict[str, Any]:
    model = cpu_name()
    return {"cpu": model, "nproc": os.cpu_count(), "loadavg": os.getloadavg(), "python": sys.version.split()[0]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--controller", choices=("pmac", "host", "both"), default="both")
    ap.add_argument("--rig", type=Path, default=RIG)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a rig override for both processes (repeatable), e.g. experiment.max_consecutive_misses=0")
    ap.add_argument("--tree", action="append", default=[], metavar="NAME=DIR", help="a python/ tree to measure (repeatable)")
    ap.add_argument("--pythonpath", action="append", default=[], metavar="DIR", help="the same as --tree DIR=DIR")
    ap.add_argument("--lockstep", action="store_true", help="also the lockstep run's wall (a second table)")
    ap.add_argument("--no-realtime", action="store_true", help="skip the real-time runs")
    ap.add_argument("--profile", action="store_true", help="one more run each, under cProfile: top 15 by tottime")
    ap.add_argument("--json", type=Path, metavar="FILE")
    a = ap.parse_args(argv)

    import forcectl

    rig = forcectl.load_rig(a.rig, a.set)
    servo_s = rig.servo_period_s
    trees: list[tuple[str, str | None]] = [tuple(t.split("=", 1)) for t in a.tree]  # type: ignore[misc]
    trees += [(d, d) for d in a.pythonpath]
    if not trees:
        trees = [("this", os.environ.get("PYTHONPATH"))]
    controllers = ["pmac", "host"] if a.controller == "both" else [a.controller]
    machine = _machine()
    print(f"machine: {machine['cpu']}, {machine['nproc']} CPUs, load average {machine['loadavg']}; rig {a.rig.name}, "
          f"pmac.baud {rig.pmac.baud}, servo {servo_s * 1e6:.3f} us; --set {a.set}; trees: {trees}")
    rt: dict[str, list[dict[str, Any]]] = {f"{n}/{c}": [] for n, _ in trees for c in controllers}
    ls: dict[str, list[dict[str, Any]]] = {k: [] for k in rt}
    for i in range(a.runs):
        for name, tree in trees:
            for c in controllers:
                if not a.no_realtime:
                    r = realtime_run(tree, c, a.rig, servo_s, a.set)
                    rt[f"{name}/{c}"].append(r)
                    print(f"run {i + 1} {name}/{c} real time: exit {r['exit_code']}, vPMAC loop "
                          f"{r.get('vpmac_loop', {}).get('core_pct', float('nan')):.2f}% of a core; {r['banner']}", flush=True)
                if a.lockstep:
                    r = lockstep_run(tree, c, a.rig, a.set)
                    ls[f"{name}/{c}"].append(r)
                    print(f"run {i + 1} {name}/{c} lockstep: exit {r['exit_code']}, loop "
                          f"{r.get('loop', {}).get('wall_s', float('nan')) * 1e3:.0f} ms", flush=True)
    machine["loadavg_after"] = os.getloadavg()
    if not a.no_realtime and a.runs > 0:
        print_realtime(rt, servo_s)
    if a.lockstep and a.runs > 0:
        print_lockstep(ls)
    profiles: dict[str, Any] = {}
    if a.profile:
        name, tree = trees[-1]
        with tempfile.TemporaryDirectory() as tmp:
            for c in controllers:
                if not a.no_realtime:
                    prof = f"{tmp}/vpmac-{c}.prof"
                    r = realtime_run(tree, c, a.rig, servo_s, a.set, profile=prof)
                    wall = float(Path(prof + ".wall").read_text())
                    profiles[f"vpmac/{name}/{c}"] = print_profile(
                        prof, wall / servo_s, f"cProfile, the virtual PMAC's process, real time, the loop on the {c} (exit "
                        f"{r['exit_code']}): its whole life, {wall:.1f} s, per servo tick of it")
                if a.lockstep:
                    prof = f"{tmp}/lockstep-{c}.prof"
                    r = lockstep_run(tree, c, a.rig, a.set, profile=prof)
                    profiles[f"lockstep/{name}/{c}"] = print_profile(
                        prof, r.get("experiment_s", float("nan")) / servo_s, f"cProfile, the lockstep run's process, the "
                        f"loop on the {c} (exit {r['exit_code']}): the whole run, per servo tick of the experiment's loop")
    print(f"\nload average after: {machine['loadavg_after']}")
    if a.json is not None:
        a.json.write_text(json.dumps({"machine": machine, "servo_s": servo_s, "sets": a.set, "realtime": rt, "lockstep": ls,
                                      "profiles": profiles}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--profiled-child"]:
        sys.exit(profiled_child(sys.argv[2], sys.argv[3], sys.argv[4:]))
    sys.exit(main())
