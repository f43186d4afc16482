"""Data gathering in the virtual PMAC: I19..I45, ``DEFINE GATHER`` .. ``LIST GATHER``.

The sources are decoded from I20/I21..I44 when gathering is set up; every
servo tick run while gathering samples them (every I19 ticks) from the
servo's tick columns, until the buffer reserved by ``DEFINE GATHER`` (or
the open memory) is full. While PLCs run the servo advances one real-time
interrupt at a time; each advance is kept (its columns, or the one tick's
record) with the plain memory words the sources name as they were during
it, and all are sampled together at the end of the advance
(:meth:`Gathering._gather_flush`): so every tick samples the memory it
had, although a PLC writes a gathered word every scan.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .. import protocol as p
from .faults import ERR_NO_ROOM, VirtualPmacError
from .registers import REGISTER_COLUMNS, memory_column

__all__ = ["Gathering"]


class Gathering:
    """The gather buffer of a virtual PMAC (a part of it)."""

    model: p.Model
    ivars: dict[int, float]
    _gather_words: int | None
    _gathering: bool
    _gather_sources: list[p.GatherSource]
    _gather_raw: dict[str, list[np.ndarray]]
    _gather_samples: int
    _gather_phase: int
    _gather_pending: list[tuple[Any, tuple[int, ...]]]
    _gather_keys: list[tuple[str, int]]
    memory: dict[tuple[str, int], int]

    if TYPE_CHECKING:

        def _register(self, kind: str, address: int, cols: dict[str, Any] | None = None) -> Any: ...

        def _open_memory_free(self) -> int: ...

    def _gather_keep(self, ticks: Any) -> None:
        """Keep an advance's ticks for the flush: columns (a dict) or one tick's record."""
        mem = self.memory
        self._gather_pending.append((ticks, tuple([mem.get(k, 0) for k in self._gather_keys])))

    def _gather_flush(self) -> None:
        """Sample the servo ticks kept since the last flush."""
        pending = self._gather_pending
        if not pending:
            return
        parts: list[dict[str, Any]] = []
        records: list[Any] = []
        record_memory: list[tuple[int, ...]] = []
        keys = self._gather_keys

        def records_part() -> None:
            if records:
                part: dict[str, Any] = {k: np.array([getattr(r, k) for r in records]) for k in REGISTER_COLUMNS}
                words = np.array(record_memory, dtype=np.int64).reshape(len(records), len(keys))
                part.update({memory_column(*key): words[:, j] for j, key in enumerate(keys)})
                parts.append(part)
                records.clear()
                record_memory.clear()

        for ticks, memory in pending:
            if isinstance(ticks, dict):
                records_part()
                n = len(ticks["time_s"])
                part = {k: ticks[k] for k in REGISTER_COLUMNS}
                part.update({memory_column(*key): np.full(n, memory[j], dtype=np.int64) for j, key in enumerate(keys)})
                parts.append(part)
            else:
                records.append(ticks)
                record_memory.append(memory)
        records_part()
        pending.clear()
        cols = parts[0] if len(parts) == 1 else {k: np.concatenate([c[k] for c in parts]) for k in parts[0]}
        self._gather_take(cols)

    def _gather_take(self, cols: dict[str, np.ndarray]) -> None:
        n = len(cols["time_s"])
        period = max(1, int(self.ivars[19]))
        # the phase: cycles until the next sample, counted from the last with
        # the I19 of then (an I19 written since counts from the next sample
        # on); the same samples however the cycles are cut into takes
        phase = self._gather_phase
        idx = np.arange(phase, n, period)
        self._gather_phase = phase - n if phase >= n else (phase - n) % period
        room = self._gather_capacity() - self._gather_samples
        take = min(room, len(idx))
        if take > 0:
            for s in self._gather_sources:
                raw = np.asarray(self._register(s.kind.name, s.address, cols))[idx[:take]]
                self._gather_raw.setdefault(s.name, []).append(raw)
            self._gather_samples += take
        if self._gather_samples >= self._gather_capacity():
            self._gathering = False  # the buffer is full (I45 = 0: no wrap)

    def _gather_capacity(self) -> int:
        # DEFINE GATHER n reserves n 48-bit words: 47 of header, then two
        # 24-bit words per 48-bit word (the client sizes it the same way);
        # GATHER with no buffer defined gathers into the open memory
        per = p.words_per_sample(self._gather_sources) if self._gather_sources else 1
        words = self._gather_words if self._gather_words is not None else self._open_memory_free()
        return max(0, 2 * (words - 47) // per)

    def _gather_setup(self) -> None:
        mask = int(self.ivars[20])
        self._gather_sources = []
        for bit in range(24):
            if mask >> bit & 1:
                try:
                    kind, address = p.decode_gather_address(int(self.ivars[21 + bit]), self.model)
                except Exception as e:  # a bad source value
                    raise VirtualPmacError(3, f"I{21 + bit}: {e}") from None
                # raw words: unsigned 24-bit X/Y, signed 48-bit D
                signed = kind in (p.GatherKind.D, p.GatherKind.L)
                self._gather_sources.append(p.GatherSource(f"I{21 + bit}", kind, address, signed=signed))
        self._gather_keys = [(s.kind.name, s.address) for s in self._gather_sources]
        self._gather_raw = {}
        self._gather_samples = 0
        self._gather_phase = 0

    # ------------------------------------------------------------ the commands

    def define_gather(self, words: int | None) -> None:
        """``DEFINE GATHER [n]``: reserve n words of open memory, or all of it.

        The buffer comes out of the card's buffer storage
        (:data:`~forcectl.pmac.virtual.OPEN_MEMORY_WORDS`); with no size it
        takes all that is free (SRM ``SIZE`` example, printed p.286: ``SIZE``
        then reports 0). A size beyond the free memory is refused with
        ERR006, "no room in buffer" (SRM error list p.43): the reservation,
        not the request, is what the virtual PMAC holds.
        """
        self._gather_flush()
        if self._gathering:
            raise VirtualPmacError(1, "DEFINE GATHER while gathering")
        self._gather_words = None  # a new definition replaces the old one
        free = self._open_memory_free()
        if words is None:
            words = free
        elif words > free:
            raise VirtualPmacError(ERR_NO_ROOM, f"DEFINE GATHER {words}: {free} words of open memory free")
        self._gather_words = words
        self._gather_setup()

    def delete_gather(self) -> None:
        """``DELETE GATHER``: stop gathering and free the buffer."""
        self._gather_flush()
        self._gathering = False
        self._gather_words = None
        self._gather_sources = []
        self._gather_keys = []
        self._gather_raw = {}
        self._gather_samples = 0

    def start_gather(self) -> None:
        """``GATHER``: start gathering (into the open memory if no buffer is defined)."""
        self._gather_flush()
        if self._gather_words is None and not self._gather_sources:
            self._gather_setup()
        self._gathering = True

    def end_gather(self) -> None:
        """``ENDGATHER``: stop gathering."""
        self._gather_flush()
        self._gathering = False

    def list_gather(self) -> list[str]:
        """``LIST GATHER``: the buffer's words as the card lists them (none if empty)."""
        self._gather_flush()
        if not self._gather_sources:
            return []
        values = {
            s.name: np.concatenate(self._gather_raw[s.name]) if self._gather_raw.get(s.name) else np.zeros(0, np.int64)
            for s in self._gather_sources
        }
        if not len(next(iter(values.values()))):
            return []
        return p.encode_gather(self._gather_sources, values, raw=True).split("\n")
