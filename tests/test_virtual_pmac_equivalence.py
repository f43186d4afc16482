"""The virtual PMAC's gathering as a PLC writes the gathered words: hand-derived words.

Gathering keeps each servo cycle with the plain memory words it samples and
samples them later (:mod:`forcectl.pmac.virtual.gathering`): at an
I-variable write, a PLC storage change, a gather command, ``LIST GATHER``
or a reset. What is gathered must not depend on when that happens. These
tests label each servo cycle with a PLC 0 that counts its scans into the
gathered words (I8 = 0: PLC 0 scans after every servo cycle), so that the
gathered words name the cycles sampled: cycle k holds k, the scans run
before it, as the word was before that cycle's scan.
"""

from __future__ import annotations

import numpy as np
import pytest

import forcectl
from forcectl.pmac import protocol as p
from forcectl.pmac.virtual import VirtualPmac
from lockstep import RIG

ACK = b"\x06"

#: Plain memory words the PLC writes (user memory, no servo register).
X_WORD, Y_WORD, D_WORD = 0x07F2, 0x07F3, 0x07F4


def _card(*overrides: str) -> VirtualPmac:
    rig = forcectl.load_rig(RIG, list(overrides))
    # a link so fast that the host's lines take no servo cycle: the cycles run are the advances
    return VirtualPmac(rig, realtime=False, baudrate=10**12)


def _send(vp: VirtualPmac, line: str) -> bytes:
    return vp.handle(line.encode() + b"\r")


def _run_to(vp: VirtualPmac, ticks: int) -> None:
    """Advance the card's clock to half a cycle past ``ticks`` servo cycles (all of them run)."""
    vp.advance((ticks + 0.5) * vp.dt - vp.clock.now())
    assert vp.axis.ticks == ticks


def _sources() -> list[p.GatherSource]:
    return [
        p.GatherSource("I21", p.GatherKind.X, X_WORD),
        p.GatherSource("I22", p.GatherKind.Y, Y_WORD),
        p.GatherSource("I23", p.GatherKind.D, D_WORD, signed=True),
    ]


def _labelled_card(i19: int, words: int, offset: int, scale: int) -> VirtualPmac:
    """PLC 0 counts its scans in P1 and writes them to the three gathered words every scan."""
    vp = _card()
    for line in [
        "I5=1 I8=0",
        f"I19={i19} I20=$7 I21=${0x400000 | X_WORD:X} I22=${Y_WORD:X} I23=${0x800000 | D_WORD:X}",
        "M190->X:$07F2,0,24,U",
        f"M191->Y:$07F3,{offset},8,U",
        "M192->D:$07F4",
        "OPEN PLC 0 CLEAR",
        "P1=P1+1",
        "M190=P1",
        "M191=P1",
        f"M192=-P1*{scale}",
        "CLOSE",
        f"DEFINE GATHER {words}",
        "ENABLE PLC 0",
        "GATHER",
    ]:
        assert _send(vp, line) == ACK, line
    return vp


def _gathered(vp: VirtualPmac, sources: list[p.GatherSource] | None = None) -> dict[str, np.ndarray]:
    sources = _sources() if sources is None else sources
    reply = _send(vp, "LIST GATHER")
    assert reply.endswith(ACK)
    text = reply[:-1].decode().replace("\r", "\n").strip()
    if not text:
        return {s.name: np.zeros(0, np.int64) for s in sources}
    return p.decode_gather_raw(text, sources)


@pytest.mark.parametrize(
    ("i19", "words", "offset", "scale", "cuts", "host_cycle"),
    [
        (3, 57, 0, 1000, [2, 6, 8, 20, 40], 6),  # 2*(57-47)//4 = 5 samples: cycles 0, 3, .., 12
        (3, 61, 4, 7, [1, 12, 13, 14, 15, 16, 40], 12),  # 7 samples: cycles 0, 3, .., 18
        (2, 53, 16, 3, [3, 4, 5, 30], 4),  # 3 samples: cycles 0, 2, 4
    ],
)
def test_a_buffer_filling_while_plc0_writes_the_gathered_words_holds_each_cycle_before_its_scan(
    i19: int, words: int, offset: int, scale: int, cuts: list[int], host_cycle: int
) -> None:
    vp = _labelled_card(i19, words, offset, scale)
    capacity = 2 * (words - 47) // 4  # X, Y and a D word: four 24-bit words a sample
    for cut in cuts:
        _run_to(vp, cut)
        assert _send(vp, "M190 P1") == f"{cut}\r{cut}\r".encode() + ACK  # cut scans so far
        if cut == host_cycle:
            # after that many scans, before the next cycle: the cycle gathers the host's word
            assert _send(vp, "M190=4660") == ACK
    got = _gathered(vp)
    cycles = i19 * np.arange(capacity)
    assert host_cycle in cycles and cycles[-1] < cuts[-1]  # the buffer filled before the end
    x = np.where(cycles == host_cycle, 4660, cycles)
    np.testing.assert_array_equal(got["I21"], x)
    np.testing.assert_array_equal(got["I22"], (cycles & 0xFF) << offset)
    np.testing.assert_array_equal(got["I23"], -scale * cycles)
    assert vp.pvars[1] == cuts[-1]  # the PLC ran on after the buffer filled


@pytest.mark.parametrize("list_between", [False, True])
def test_lowering_i19_mid_gather_samples_the_same_cycles_whether_or_not_the_host_lists_between(
    list_between: bool,
) -> None:
    # I19 = 4: cycle 0 is sampled, the next is due at cycle 4. I19 = 1 after
    # cycle 0: the sample due at cycle 4 is taken, then every cycle (the
    # period counts from the last sample). A LIST GATHER in between is a
    # read: it must not move the samples.
    vp = _labelled_card(4, 47 + 100, 0, 1)
    _run_to(vp, 1)
    assert _send(vp, "I19=1") == ACK
    _run_to(vp, 2)
    if list_between:
        assert _gathered(vp)["I21"].tolist() == [0]
    _run_to(vp, 7)
    np.testing.assert_array_equal(_gathered(vp)["I21"], [0, 4, 5, 6])


@pytest.mark.parametrize(("scans", "i19"), [(5, 1), (20, 1), (20, 3)])
def test_a_reset_a_plc_commands_keeps_the_cycles_gathered_before_it(scans: int, i19: int) -> None:
    # every cycle run while gathering is gathered, up to the reset that stops
    # it, whether or not the PLC wrote memory in between (the tree before
    # the keep-and-flush change dropped the cycles since the PLC's last
    # memory write: this PLC writes none, so it kept only the first)
    vp = _card()
    for line in [
        f"I5=2 I8=0 I19={i19} I20=$1 I21=${0x400000 | X_WORD:X}",
        "M190->X:$07F2,0,24,U",
        "M190=7",
        "OPEN PLC 1 CLEAR",
        "P1=P1+1",
        f"IF (P1={scans})",
        'CMD"$$$"',
        "ENDIF",
        "CLOSE",
        "DEFINE GATHER 200",
        "ENABLE PLC 1",
        "GATHER",
    ]:
        assert _send(vp, line) == ACK, line
    vp.advance((scans + 10) * vp.dt)
    assert not vp.plc_enabled  # the reset disabled the PLC (cycles 0 .. scans-1 ran before)
    got = _gathered(vp, _sources()[:1])["I21"]
    np.testing.assert_array_equal(got, np.full(len(range(0, scans, i19)), 7))


def test_lines_after_a_stored_approx_line_are_refused_once_the_tolerance_is_gone_and_nothing_fails_inside() -> None:
    # a line is checked as the whole program compiles (``~`` needs the
    # undocumented tolerance, ERR003 without it): once plc_approx_tolerance is
    # None the stored ``IF (P1~3)`` refuses every line entered after it, in
    # the same buffer session or a later one, and the card answers ERR003
    # itself instead of through an internal failure
    vp = _card()
    vp.plc_approx_tolerance = 0.25
    for line in ["OPEN PLC 1 CLEAR", "IF (P1~3)", "CLOSE"]:
        assert _send(vp, line) == ACK, line
    vp.plc_approx_tolerance = None
    err3 = b"\x07ERR003\r"
    assert [_send(vp, line) for line in ["OPEN PLC 1", "P2=1", "ENDIF", "CLOSE"]] == [ACK, err3, err3, ACK]
    assert [_send(vp, line) for line in ["OPEN PLC 2 CLEAR", "P3=1", "CLOSE", "OPEN PLC 1", "P4=1", "CLOSE"]] == [
        ACK, ACK, ACK, ACK, err3, ACK]
    assert _send(vp, "ENABLE PLC 1") == err3
    assert vp.plc[1] == ["IF (P1~3)"] and vp.plc[2] == ["P3=1"]
    assert vp.internal_failures == 0, vp.last_internal_failure
