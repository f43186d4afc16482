"""Sweep points in chunks on any :class:`concurrent.futures.Executor`.

A sweep (:func:`forcectl.sim.sweep`, :func:`forcectl.sim.robust.robust_study`)
is a list of cascade configurations sharing one reference. Run in process,
one native :class:`forcectl._native.SweepJob` runs them all on the cores of
this machine. Given an executor (a thread pool, a process pool,
``dask.distributed``'s ``Client.get_executor()``), the list is cut into
chunks and each chunk is one :class:`SweepChunk`: plain data (the cascade
configuration dicts, the reference array, the step's numbers), picklable,
run by :func:`run_chunk` as a native sweep job with the GIL released. Every
point is one independent, seeded run, so the results, put back in order,
are those of the in-process sweep bit for bit, whatever the executor and
the chunking.

The executor is the engine; this module only cuts, submits, counts and
reassembles (no scheduler of its own).

:func:`point_configs` builds the points' configurations for either path:
each point's overrides validated as :meth:`forcectl.config.Rig.with_overrides`
validates them, with the same errors. A sweep over the force PI's zero and
loop gain (the paper's Figure 9 and 10 grids) validates each distinct value
once and varies only the PI's gains of one base configuration.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np
from numpy.typing import NDArray

from .. import _native
from .._progress import Progress
from ..errors import ConfigError

if TYPE_CHECKING:
    from ..config import Rig
    from .build import CascadeConfig, Fidelity

__all__ = ["DEFAULT_CHUNKS", "FORCE_LAW_KEYS", "SweepChunk", "as_executor", "point_configs", "run_chunk", "run_chunks"]

#: A sweep on an executor is cut into this many chunks by default (fewer when
#: there are fewer points): enough to balance a few dozen workers and to show
#: progress, few enough that the per-chunk cost (pickling, a job) stays small.
DEFAULT_CHUNKS = 64

#: The keys :func:`point_configs` varies without rebuilding the rig: the
#: force PI as the paper gives it, Kp = loop_gain / contact stiffness and
#: Ki = Kp * zero. They enter the rig's checks only through the loop gain,
#: the zero and the pair's Ki (its overflow); in the configuration only
#: through the force PI's ``kp`` and ``ki``.
FORCE_LAW_KEYS = ("force_loop.loop_gain", "force_loop.zero")


def point_configs(
    rig: Rig, points: Sequence[Mapping[str, Any]], fidelity: Fidelity
) -> tuple[list[CascadeConfig], list[int], list[str | None]]:
    """The cascade configuration of each point: the rig with the point's overrides.

    Parameters
    ----------
    rig : forcectl.config.Rig
        The base rig.
    points : sequence of mapping of str to value
        Each point's dotted-key overrides.
    fidelity : {"physical", "linear"}
        The model.

    Returns
    -------
    configs : list of CascadeConfig
        The configurations of the valid points, in order
        (:func:`forcectl.sim.build.cascade_config` of
        ``rig.with_overrides(point)``, the same dicts).
    index : list of int
        The point each configuration belongs to.
    errors : list of str or None
        Per point: None, or why its overrides were refused (the message of
        :meth:`~forcectl.config.Rig.with_overrides`).

    Notes
    -----
    When every point overrides only :data:`FORCE_LAW_KEYS` of a rig whose
    PI is given by loop gain and zero, each distinct value is validated once
    through :meth:`~forcectl.config.Rig.with_overrides`, and a point whose
    values all passed (and whose ``Kp * zero`` is finite) is the base
    configuration with the PI's ``kp`` and ``ki`` of its rig. Any other point
    (a refused value, an overflow, another key) is built in full, so its
    error is the one a single run reports.
    """
    from .build import cascade_config

    def full(point: Mapping[str, Any]) -> CascadeConfig:
        return cascade_config(rig.with_overrides(point), fidelity)

    configs: list[CascadeConfig] = []
    index: list[int] = []
    errors: list[str | None] = [None] * len(points)
    fl = rig.force_loop
    fast = (
        fl.law == "pi"
        and fl.loop_gain is not None
        and fl.zero is not None
        and all(k in FORCE_LAW_KEYS for p in points for k in p)
    )
    base = cascade_config(rig, fidelity) if fast and points else None
    # (key, type, value) -> the rig's Kp (loop gain) or zero after validation,
    # or None when refused (NaN, never equal to itself, is validated each time)
    checked: dict[tuple[str, type, float], float | None] = {}

    def value_of(key: str, v: Any) -> float | None:
        if type(v) not in (int, float):  # bool, str, None, ...: the full path judges them
            return None
        memo = (key, type(v), v)
        if memo not in checked:
            try:
                one = rig.with_overrides({key: v})
            except (ConfigError, ValueError):
                checked[memo] = None
            else:
                checked[memo] = one.force_loop_kp_mm_per_n if key == FORCE_LAW_KEYS[0] else one.force_loop.zero
        return checked[memo]

    g, z = FORCE_LAW_KEYS
    kp0, zero0 = rig.force_loop_kp_mm_per_n, fl.zero
    pi0 = base["force_pi"] if base is not None else None
    for i, point in enumerate(points):
        cfg: CascadeConfig | None = None
        if base is not None and pi0 is not None:
            # a key left out keeps the rig's value (None in a point removes it: the full path)
            kp = value_of(g, point[g]) if g in point else kp0
            zero = value_of(z, point[z]) if z in point else zero0
            if kp is not None and zero is not None:
                ki = kp * zero  # Rig.force_loop_ki_mm_per_n_s of the point's rig
                if math.isfinite(ki):
                    cfg = base.copy()
                    cfg["force_pi"] = {**pi0, "kp": kp, "ki": ki}
        try:
            configs.append(cfg if cfg is not None else full(point))
            index.append(i)
        except (ConfigError, ValueError) as e:
            errors[i] = str(e)
    return configs, index, errors


@dataclass(frozen=True)
class SweepChunk:
    """One chunk of a sweep: everything a worker needs, as plain picklable data.

    Attributes
    ----------
    configs : list of dict
        The cascade configurations (:func:`forcectl.sim.cascade_config`) of
        the chunk's points, in order.
    reference : numpy.ndarray
        Force reference per servo tick, N, shared by every point.
    t0_s, y0, r0, r1 : float
        The step the metrics are taken on (s, N, N, N).
    final_window_s : float
        End of the record whose median is the final value, s.
    signal : {"measured", "true"}
        The force the step metrics are taken on.
    threads : int
        Native threads of this chunk's job.
    """

    configs: list[CascadeConfig]
    reference: NDArray[np.float64]
    t0_s: float
    y0: float
    r0: float
    r1: float
    final_window_s: float
    signal: str
    threads: int

    def job(self) -> _native.SweepJob:
        """Start the chunk's native sweep job (it runs at once, off the GIL).

        Returns
        -------
        forcectl._native.SweepJob
            The running job.
        """
        return _native.SweepJob(
            self.configs, self.reference, t0_s=self.t0_s, y0=self.y0, r0=self.r0, r1=self.r1,
            final_window_s=self.final_window_s, signal=self.signal,  # type: ignore[arg-type]
            threads=self.threads,
        )


def run_chunk(chunk: SweepChunk) -> dict[str, Any]:
    """Run one chunk and return its metrics (what a worker executes).

    Parameters
    ----------
    chunk : SweepChunk
        The chunk.

    Returns
    -------
    dict
        :meth:`forcectl._native.SweepJob.result` as plain data: one
        ``numpy.ndarray`` per metric, shape ``(len(chunk.configs),)``, and
        ``error`` (a list: None or why the point failed).
    """
    job = chunk.job()
    try:
        return dict(job.result())
    except BaseException:
        job.cancel()
        raise


def as_executor(executor: Any) -> cf.Executor:
    """The :class:`concurrent.futures.Executor` an ``executor=`` argument means.

    Parameters
    ----------
    executor : concurrent.futures.Executor or dask.distributed.Client
        An executor, or anything with ``get_executor()`` returning one (a
        ``dask.distributed.Client``).

    Returns
    -------
    concurrent.futures.Executor
        The executor.

    Raises
    ------
    forcectl.errors.ConfigError
        For anything else.
    """
    if isinstance(executor, cf.Executor):
        return executor
    get = getattr(executor, "get_executor", None)
    if callable(get):
        ex = get()
        if isinstance(ex, cf.Executor):
            return ex
    raise ConfigError(
        f"sweep: executor = {executor!r}: must be a concurrent.futures.Executor (or a dask.distributed.Client)",
        field="executor",
    )


def chunk_bounds(n: int, chunk_size: int | None) -> list[tuple[int, int]]:
    """Cut ``n`` points into consecutive ``[start, stop)`` chunks.

    Parameters
    ----------
    n : int
        Number of points.
    chunk_size : int >= 1, optional
        Points per chunk; default ``ceil(n / DEFAULT_CHUNKS)``.

    Returns
    -------
    list of (int, int)
        The chunks, in order.

    Raises
    ------
    forcectl.errors.ConfigError
        For a chunk size that is not a positive integer.
    """
    if chunk_size is None:
        chunk_size = max(1, math.ceil(n / DEFAULT_CHUNKS))
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int | np.integer) or chunk_size < 1:
        raise ConfigError(f"sweep: chunk_size = {chunk_size!r}: must be an integer >= 1", field="chunk_size", value=chunk_size)
    size = int(chunk_size)
    return [(a, min(a + size, n)) for a in range(0, n, size)]


def run_chunks(
    executor: Any,
    configs: Sequence[CascadeConfig],
    reference: NDArray[np.float64],
    *,
    t0_s: float,
    y0: float,
    r0: float,
    r1: float,
    final_window_s: float,
    signal: str,
    threads: int | None,
    chunk_size: int | None,
    progress: bool | TextIO | None,
    delay_s: float | None,
) -> dict[str, Any]:
    """Run the points on an executor in chunks; the metrics of every point, in order.

    Parameters
    ----------
    executor : concurrent.futures.Executor or dask.distributed.Client
        Where the chunks run (:func:`as_executor`).
    configs : sequence of dict
        Cascade configurations, one per point.
    reference : numpy.ndarray
        Force reference per servo tick, N.
    t0_s, y0, r0, r1, final_window_s, signal
        As :class:`SweepChunk`.
    threads : int, optional
        Native threads per chunk; default 1 (the executor's workers are the
        parallelism).
    chunk_size : int, optional
        Points per chunk (:func:`chunk_bounds`).
    progress : bool or file, optional
        The progress bar (:class:`forcectl._progress.Progress`), counting the
        points of each chunk as it finishes.
    delay_s : float or None
        Seconds before the bar shows; ``None``: :data:`forcectl._progress.DELAY_S`.

    Returns
    -------
    dict
        As :func:`run_chunk`, over every point in the order of ``configs``.

    Notes
    -----
    An exception while waiting (a ``KeyboardInterrupt``, a chunk that
    raised) cancels every chunk not yet started and is raised again; a
    chunk already running on a worker finishes there, its result dropped.
    """
    ex = as_executor(executor)
    bounds = chunk_bounds(len(configs), chunk_size)
    ref = np.ascontiguousarray(reference, dtype=np.float64)
    per_chunk = 1 if threads is None else int(threads)
    futures: list[cf.Future[dict[str, Any]]] = []
    bar = Progress("sweep", total=len(configs), out=progress, delay_s=delay_s)
    try:
        for a, b in bounds:
            chunk = SweepChunk(list(configs[a:b]), ref, t0_s, y0, r0, r1, final_window_s, signal, per_chunk)
            futures.append(ex.submit(run_chunk, chunk))
        size = {f: b - a for f, (a, b) in zip(futures, bounds)}
        pending: set[cf.Future[dict[str, Any]]] = set(futures)
        with bar:
            while pending:
                done, pending = cf.wait(pending, timeout=0.1, return_when=cf.FIRST_COMPLETED)
                for f in done:
                    f.result()  # a chunk that raised stops the sweep here
                    bar.advance(n=size[f])
        parts = [f.result() for f in futures]
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    return _concatenate(parts)


def _concatenate(parts: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in parts[0]:
        if name == "error":
            out[name] = [e for p in parts for e in p[name]]
        else:
            out[name] = np.concatenate([np.asarray(p[name]) for p in parts])
    return out
