"""What a PLC program running on the virtual PMAC reads and writes.

:class:`DeviceEnv` is the :class:`~forcectl.pmac.virtual.plc_lang.PlcEnv`
of one PLC over the virtual PMAC:

* I-variables through the device's own write path (:meth:`set_variable`,
  as ``In=`` from the host: integer ones roll over, a motor's servo ones
  retune its PID); P and Q variables are the device's;
* M-variables through their definitions and the register map
  (:mod:`.registers`): ``M161->D:$0028`` is motor 1's commanded position, a
  write moves the command from the next servo cycle; the A/D, encoder and
  DAC words are the servo's, ``X:``/``Y:`` bit fields signed or unsigned,
  ``D:`` 48-bit words;
* ``CMD"..."`` runs the text through the same interpreter as a host line,
  its replies discarded; an error in it does not stop the PLC (PMAC Software
  Reference p.306, ``COMMAND``: "PMAC will not issue an acknowledging
  character (<ACK> or <LF>) to a valid command issued from a program"; an
  invalid one gets a ``<BELL>`` unless I6 = 2, which this model does not
  send: it records the error in ``plc_command_errors``, there is no
  unsolicited output to the host here). Each PLC keeps its own addressed
  motor and coordinate system for its commands (start: ``#1``, ``&1``), so
  a ``CMD"#2K"`` does not readdress the host's commands: not found in the
  pages available, the model's documented choice;
* ``SEND"..."`` is appended to :attr:`Plcs.plc_sent` (``(plc, text)``): the
  card would send it to the host as an unsolicited message; this model does
  not put it on the link.

The per-scan path is plain Python: a P read is a dict look-up, an M read a
cached definition and the register map's one-word read, no numpy.
"""

from __future__ import annotations

from typing import Protocol

from .faults import VirtualPmacError
from .interpreter import Device, Interpreter
from .plc_lang import Accessors

__all__ = ["DeviceEnv"]


class Card(Device, Protocol):
    """What a PLC's environment needs of the virtual PMAC (beyond the interpreter's :class:`Device`)."""

    ivars: dict[int, float]
    pvars: dict[int, float]
    qvars: dict[int, float]
    plc_sent: list[tuple[int, str]]
    plc_command_errors: list[tuple[int, str, int]]

    def _m_read(self, n: int) -> float: ...

    def _m_write(self, n: int, value: float, *, servo_cycle: bool = False) -> None: ...


class DeviceEnv:
    """The PLC environment of PLC ``plc`` on a virtual PMAC.

    Parameters
    ----------
    dev : Card
        The virtual PMAC.
    plc : int
        The PLC's number (0..31): its CMD addressing and SEND records.
    """

    __slots__ = ("dev", "plc", "motor", "cs", "_set_i", "_set_m")

    def __init__(self, dev: Card, plc: int) -> None:
        self.dev = dev
        self.plc = plc
        self.motor = 1
        self.cs = 1

        def set_i(n: int, value: float) -> None:
            dev.set_variable("I", n, value)

        def set_m(n: int, value: float) -> None:
            dev._m_write(n, value, servo_cycle=True)

        self._set_i, self._set_m = set_i, set_m

    def get(self, kind: str, n: int) -> float:
        """Get variable ``kind``\\ ``n`` (I, P, Q or M)."""
        dev = self.dev
        if kind == "P":
            return dev.pvars.get(n, 0.0)
        if kind == "M":
            return dev._m_read(n)
        if kind == "Q":
            return dev.qvars.get(n, 0.0)
        return dev.ivars.get(n, 0.0)

    def set(self, kind: str, n: int, value: float) -> None:
        """Write variable ``kind``\\ ``n`` as the PLC's statement does (the statement checked the value: :func:`~.plc_lang.finite`).

        Raises
        ------
        VirtualPmacError
            For an I-variable write the card refuses (a gain out of range:
            the scan's fault, see :meth:`Plcs._scan`).
        """
        dev = self.dev
        if kind == "P":
            dev.pvars[n] = value
        elif kind == "M":
            dev._m_write(n, value, servo_cycle=True)
        elif kind == "Q":
            dev.qvars[n] = value
        else:
            dev.set_variable("I", n, value)

    def accessors(self) -> Accessors:
        """The card's own variables for a structured scan (:func:`~.plc_lang.accessors`).

        P, Q and I are the card's dicts now (a reset replaces them: a scan
        takes them again after each CMD); the I write goes through
        :meth:`set_variable`, the M-variables through their definitions.
        """
        dev = self.dev
        return dev.pvars, dev.qvars, dev.ivars, self._set_i, dev._m_read, self._set_m

    def cmd(self, text: str) -> None:
        """Run ``text`` as a command line (replies dropped, errors do not stop the PLC)."""
        dev = self.dev
        host = dev.addressed_motor, dev.addressed_cs
        dev.addressed_motor, dev.addressed_cs = self.motor, self.cs
        try:
            Interpreter(dev, text, []).run()
        except VirtualPmacError as e:
            dev.plc_command_errors.append((self.plc, text, e.code))
        finally:
            self.motor, self.cs = dev.addressed_motor, dev.addressed_cs
            dev.addressed_motor, dev.addressed_cs = host

    def send(self, text: str) -> None:
        """Record a SEND message (not put on the link; see the module notes)."""
        self.dev.plc_sent.append((self.plc, text))
