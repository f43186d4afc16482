"""The PMAC(1) PLC language, compiled once to Python closures.

A PLC program (the lines stored between ``OPEN PLC n`` and ``CLOSE``) is
tokenized, parsed and compiled to a flat list of operations (closures over
Python code generated once and compiled with :func:`compile`), so a scan
costs a few microseconds, not a re-parse.

Sources (the manual excerpts this module follows):

* PMAC User Manual, "Computational Features": *Logical Operators* (p.155):
  ``&`` has the precedence of ``*`` and ``/``; ``|`` and ``^`` that of ``+``
  and ``-``; on floating-point values they work on the fractional as well as
  the integer bits; I15 selects degrees or radians for the trigonometric
  functions; the functions are SIN, COS, TAN, ASIN, ACOS, ATAN, ATAN2, SQRT,
  LN, EXP, ABS, INT.
* PMAC User Manual, "Compound Conditions" (p.162): AND has precedence over
  OR (ORs combine blocks of ANDed simple conditions); simple conditions must
  not be parenthesized (``IF((P1>-20) AND (P1<20))`` is rejected as illegal
  syntax); single-line condition actions (``IF (P1<0) P1=0``) are for motion
  programs, *not* PLC programs.
* PMAC Software Reference (PMAC2 edition), "PMAC Mathematical Features"
  (pp.362-363): ``*``, ``/``, ``%``, ``&`` bind tighter than ``+``, ``-``,
  ``|``, ``^``; the same priority is left to right; the worked examples
  ``3&-3 = 1``, ``0.875&-1.75 = 0.25``, ``0.875|-1.75 = -0.375``,
  ``3^-3 = -2``, ``0.5^0.875 = 0.375`` (two's-complement bits of the fixed
  point value, fractional bits included).
* PMAC Software Reference, WHILE (p.357): in PLC programs only the
  multi-line form ``WHILE ({condition})`` ... ``ENDWHILE``.
* PMAC User Manual p.238 / Quick Reference Guide p.61: a background PLC
  (1-31) "executes one scan (to the end or to an ENDWHILE statement)"; PLC 0
  runs one scan per real-time interrupt and must stay shorter than one RTI
  period or it trips the watchdog.
* The error codes: ``/work/shared/reference/pmac-protocol.md`` §5 (ERR003
  syntax, ERR009 structural error, ERR016 improperly structured program).

Not found in the manual excerpts available (so parameters, not constants):

* the tolerance of ``~`` / ``!~`` (``approx_tolerance``; a program that
  uses them cannot be compiled without it);
* whether a true ENDWHILE also ends the scan of PLC 0 (``while_ends_scan``;
  the background rule is documented, PLC 0's is not);
* ``%`` with a negative divisor follows a Delta Tau forum answer for Turbo
  PMAC (thread "About Modulo operation", 2012): the result lies in
  ``[-|y|, |y|)``; a positive divisor gives ``[0, y)``; ``x%0`` is 0 there.
  Division by zero is not documented: it raises :class:`PlcMathError`.
* ``ATAN2(e)`` takes one argument and uses Q0 as the cosine (x) argument:
  this follows the Turbo PMAC Software Reference from memory, NOT checked
  against a PMAC1 manual here.
* ``P(expression)`` indirect addressing: not found for PMAC1, refused with
  ERR003.
* Multi-line conditions (a line starting with ``AND (...)``/``OR (...)``
  after an IF/WHILE line, User Manual p.162) are valid PMAC but not
  implemented: the excerpt found stops before saying how the lines combine;
  they are rejected with ERR003.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from forcectl.pmac.protocol import plc as p
from forcectl.pmac.protocol.variables import MDefinition

__all__ = [
    "Compiler",
    "DictEnv",
    "PlcEnv",
    "PlcError",
    "PlcMathError",
    "PlcWatchdogError",
    "Program",
    "compile_program",
    "finite",
]

#: Error codes (pmac-protocol.md §5).
ERR_SYNTAX = "ERR003"
ERR_STRUCTURE = "ERR009"
ERR_BAD_STRUCTURE_RUN = "ERR016"


class PlcError(Exception):
    """A PLC line the PMAC rejects.

    Attributes
    ----------
    code : str
        The PMAC error code (``ERR003``, ``ERR009``, ``ERR016``).
    line : int
        0-based index of the offending program line (-1 if none).
    """

    def __init__(self, code: str, line: int, message: str) -> None:
        super().__init__(f"{code} line {line}: {message}")
        self.code = code
        self.line = line


class PlcWatchdogError(RuntimeError):
    """A scan exceeded its operation budget (the PMAC's watchdog would trip)."""


class PlcMathError(ArithmeticError):
    """An arithmetic operation the manual does not define (division by zero)."""


class PlcEnv(Protocol):
    """What a PLC reads and writes: I, P, Q, M variables and the CMD/SEND handlers.

    ``kind`` is one of ``"I"``, ``"P"``, ``"Q"``, ``"M"``; M-variables are read
    and written through their definitions (the env's business).
    """

    def get(self, kind: str, n: int) -> float: ...

    def set(self, kind: str, n: int, value: float) -> None: ...

    def cmd(self, text: str) -> None: ...

    def send(self, text: str) -> None: ...


@dataclass
class DictEnv:
    """A plain :class:`PlcEnv`: variables in dicts, M-variables through definitions.

    ``X:``/``Y:`` definitions read and write bit fields of 24-bit words in
    ``memory`` (signed ``S`` or unsigned ``U``); ``D:``/``L:`` hold a value per
    address; an undefined M-variable holds its own value. (The virtual PMAC's
    ``Registers._m_read``/``_m_write`` own the real register map; this class is
    for tests and stand-alone use.)
    """

    vars: dict[tuple[str, int], float] = field(default_factory=dict)
    mdefs: dict[int, MDefinition] = field(default_factory=dict)
    memory: dict[tuple[str, int], float] = field(default_factory=dict)
    commands: list[str] = field(default_factory=list)
    sent: list[str] = field(default_factory=list)

    def define(self, n: int, text: str) -> None:
        """Define M-variable ``n`` (``Y:$C006,8,16,S``)."""
        self.mdefs[n] = MDefinition.parse(text).normalized()

    def get(self, kind: str, n: int) -> float:
        """Value of variable ``kind``\\ ``n``."""
        d = self.mdefs.get(n) if kind == "M" else None
        if d is None or d.address is None:
            return self.vars.get((kind, n), 0.0)
        if d.kind in ("X", "Y"):
            return float(d.field_of(int(self.memory.get((d.kind, d.address), 0))))
        return float(self.memory.get((d.kind, d.address), 0.0))

    def set(self, kind: str, n: int, value: float) -> None:
        """Write variable ``kind``\\ ``n``."""
        d = self.mdefs.get(n) if kind == "M" else None
        if d is None or d.address is None:
            self.vars[(kind, n)] = float(value)
            return
        if d.kind in ("X", "Y"):
            self.memory[(d.kind, d.address)] = d.with_field(int(self.memory.get((d.kind, d.address), 0)), value)
        elif d.kind == "D":
            self.memory[(d.kind, d.address)] = float(int(round(value)))
        else:
            self.memory[(d.kind, d.address)] = float(value)

    def cmd(self, text: str) -> None:
        """Record a CMD string."""
        self.commands.append(text)

    def send(self, text: str) -> None:
        """Record a SEND string."""
        self.sent.append(text)


# ------------------------------------------------------------------ arithmetic


def _bits(a: float, b: float, op: Callable[[int, int], int]) -> float:
    """Bit-by-bit ``op`` on two's-complement binary values, fraction bits included (SRM p.362)."""
    na, da = float(a).as_integer_ratio()
    nb, db = float(b).as_integer_ratio()
    d = max(da, db)
    r = op(na * (d // da), nb * (d // db))
    return r / d


def band(a: float, b: float) -> float:
    """PMAC ``a & b``."""
    return _bits(a, b, lambda x, y: x & y)


def bor(a: float, b: float) -> float:
    """PMAC ``a | b``.

    The SRM's example ``0.875|-1.75 = -0.375`` disagrees with its own
    ``0.875&-1.75 = 0.25`` under any bitwise reading (``a|b = a+b-(a&b)``
    gives -1.125, and an OR cannot clear the .111 fraction bits of 0.875);
    this follows the two's-complement rule the other examples obey.
    """
    return _bits(a, b, lambda x, y: x | y)


def bxor(a: float, b: float) -> float:
    """PMAC ``a ^ b``."""
    return _bits(a, b, lambda x, y: x ^ y)


def div(a: float, b: float) -> float:
    """PMAC ``a / b`` (division by zero: :class:`PlcMathError`, not documented)."""
    if b == 0:
        raise PlcMathError(f"division of {a} by zero")
    return a / b


def mod(a: float, b: float) -> float:
    """PMAC ``a % b``: ``[0, b)`` for b > 0, ``[-|b|, |b|)`` for b < 0, 0 for b = 0 (see module doc)."""
    if b > 0:
        return math.fmod(math.fmod(a, b) + b, b)
    if b < 0:
        m = -2.0 * b
        return math.fmod(math.fmod(a - b, m) + m, m) + b
    return 0.0


_CMP = {"=": "==", "!=": "!=", "<": "<", ">": ">", "!<": ">=", "!>": "<="}
_FUNCS = ("ABS", "INT", "SQRT", "EXP", "LN", "SIN", "COS", "TAN", "ASIN", "ACOS", "ATAN", "ATAN2")
_KEYWORDS = {"IF", "ELSE", "ENDIF", "ENDI", "WHILE", "ENDWHILE", "ENDW", "AND", "OR", "CMD", "SEND", *_FUNCS}

def _tokenize(text: str, line: int) -> list[tuple[str, str]]:
    try:
        out = p.plc_tokens(text)
    except ValueError as e:
        raise PlcError(ERR_SYNTAX, line, str(e)) from None
    for kind, tok in out:
        if kind == "name" and tok not in _KEYWORDS:
            raise PlcError(ERR_SYNTAX, line, f"unknown word {tok!r}")
    return out


@dataclass
class _Parser:
    toks: list[tuple[str, str]]
    line: int
    degrees: bool
    approx_tolerance: float | None
    i: int = 0

    def peek(self) -> tuple[str, str] | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def take(self) -> tuple[str, str]:
        t = self.peek()
        if t is None:
            raise PlcError(ERR_SYNTAX, self.line, "line ends too early")
        self.i += 1
        return t

    def expect(self, tok: str) -> None:
        t = self.take()
        if t[1] != tok:
            raise PlcError(ERR_SYNTAX, self.line, f"expected {tok!r}, got {t[1]!r}")

    def err(self, msg: str) -> PlcError:
        return PlcError(ERR_SYNTAX, self.line, msg)

    # expressions -> Python source
    def expr(self) -> str:
        left = self.term()
        while (t := self.peek()) is not None and t[1] in ("+", "-", "|", "^"):
            self.i += 1
            right = self.term()
            left = {"+": f"({left}+{right})", "-": f"({left}-{right})",
                    "|": f"_bor({left},{right})", "^": f"_bxor({left},{right})"}[t[1]]
        return left

    def term(self) -> str:
        left = self.unary()
        while (t := self.peek()) is not None and t[1] in ("*", "/", "%", "&"):
            self.i += 1
            right = self.unary()
            left = {"*": f"({left}*{right})", "/": f"_div({left},{right})",
                    "%": f"_mod({left},{right})", "&": f"_band({left},{right})"}[t[1]]
        return left

    def unary(self) -> str:
        t = self.peek()
        if t is not None and t[1] == "-":
            self.i += 1
            return f"(-{self.unary()})"
        return self.primary()

    def primary(self) -> str:
        kind, tok = self.take()
        if kind == "num":
            return repr(float(tok))
        if kind == "hex":
            return repr(float(int(tok[1:], 16)))
        if kind == "var":
            t = self.peek()
            if t is not None and t[1] == "(":
                raise self.err("indirect addressing is not supported")
            return f"_g({tok[0]!r},{int(tok[1:])})"
        if kind == "name" and tok in ("P", "Q", "I", "M"):
            raise self.err("indirect addressing is not supported")
        if kind == "name" and tok in _FUNCS:
            self.expect("(")
            a = self.expr()
            self.expect(")")
            return self.function(tok, a)
        if tok == "(":
            e = self.expr()
            self.expect(")")
            return e
        raise self.err(f"unexpected {tok!r} in an expression")

    def function(self, name: str, a: str) -> str:
        if name in ("SIN", "COS", "TAN"):
            arg = f"_rad({a})" if self.degrees else a
            return f"_m.{name.lower()}({arg})"
        if name in ("ASIN", "ACOS", "ATAN"):
            r = f"_m.{name.lower()}({a})"
            return f"_deg({r})" if self.degrees else r
        if name == "ATAN2":
            r = f"_m.atan2({a},_g('Q',0))"
            return f"_deg({r})" if self.degrees else r
        return {"ABS": f"abs({a})", "INT": f"float(_m.floor({a}))", "SQRT": f"_m.sqrt({a})",
                "EXP": f"_m.exp({a})", "LN": f"_m.log({a})"}[name]

    def condition(self) -> str:
        self.expect("(")
        ors: list[str] = []
        ands: list[str] = []
        while True:
            a = self.expr()
            kind, c = self.take()
            if kind != "op" or c not in (*_CMP, "~", "!~"):
                raise self.err(f"expected a comparator, got {c!r}")
            b = self.expr()
            if c in ("~", "!~"):
                if self.approx_tolerance is None:
                    raise ValueError("the tolerance of ~ is not documented here: pass approx_tolerance")
                neg = "not " if c == "!~" else ""
                ands.append(f"({neg}abs(({a})-({b}))<={self.approx_tolerance!r})")
            else:
                ands.append(f"(({a}){_CMP[c]}({b}))")
            t = self.take()
            if t[1] == ")":
                ors.append(" and ".join(ands))
                return " or ".join(f"({x})" for x in ors)
            if t[1] == "AND":
                continue
            if t[1] == "OR":
                ors.append(" and ".join(ands))
                ands = []
                continue
            raise self.err(f"expected AND, OR or ')', got {t[1]!r}")


# ------------------------------------------------------------------ program

_ASSIGN, _JUMP_FALSE, _JUMP, _ENDWHILE = 0, 1, 2, 3

#: A variable read in generated source, ``_g('P',105)``.
_READ = re.compile(r"_g\('([IPQM])',(\d+)\)")
#: The same read in a structured scan function: P and Q straight from their mappings.
_FAST_READ = {"P": r"_P.get(\2,0.0)", "Q": r"_Q.get(\2,0.0)", "I": r"_I.get(\2,0.0)", "M": r"_gM(\2)"}


def finite(kind: str, n: int, value: float) -> float:
    """``value`` for a statement's write to ``kind``\\ ``n``: a number the PMAC holds.

    Raises
    ------
    PlcMathError
        For an infinite or NaN value (no PMAC value: the scan's fault).
    """
    if value - value != 0.0:  # inf or NaN
        raise PlcMathError(f"{kind}{n} = {value}: not a number the PMAC holds")
    return value


class _Via:
    """A mapping face of a :class:`PlcEnv` for one kind of variable (the structured scan's P/Q/I)."""

    __slots__ = ("env", "kind")

    def __init__(self, env: PlcEnv, kind: str) -> None:
        self.env, self.kind = env, kind

    def get(self, n: int, default: float) -> float:
        return self.env.get(self.kind, n)

    def __setitem__(self, n: int, value: float) -> None:
        self.env.set(self.kind, n, value)


#: What a structured scan reads and writes through: P, Q, I mappings (``.get(n, 0.0)``,
#: P and Q also ``[n] = v``), the I write, the M read and the M write.
Accessors = tuple[Any, Any, Any, Callable[[int, float], None], Callable[[int], float], Callable[[int, float], None]]


def accessors(env: PlcEnv) -> Accessors:
    """The accessors of ``env``: its own (``env.accessors()``) or faces of its get/set."""
    own = getattr(env, "accessors", None)
    if own is not None:
        got: Accessors = own()
        return got
    return (_Via(env, "P"), _Via(env, "Q"), _Via(env, "I"),
            lambda n, v: env.set("I", n, v), lambda n: env.get("M", n), lambda n, v: env.set("M", n, v))


@dataclass
class Program:
    """A compiled PLC program.

    Parameters
    ----------
    lines : list of str
        The stored text (what ``LIST PLC`` gives back; not normalized).
    ops : list
        Compiled operations (internal).
    while_ends_scan : bool
        True: a true WHILE's ENDWHILE ends the scan and the next scan resumes
        at the WHILE (the background rule, User Manual p.238). False: the loop
        repeats within the scan (then only the budget stops a runaway).
    budget : int
        Operations allowed in one scan before :class:`PlcWatchdogError`.
    structured : callable or None
        The whole scan as one Python function (internal): a program with no
        WHILE and no more operations than ``budget`` runs as straight-line
        code with its IF/ELSE blocks, which cannot resume mid-program or
        reach the budget; the same operations in the same order, counted the
        same, as the ``ops`` interpreter (``tests/test_plc_lang.py`` holds
        the two to each other).
    """

    lines: list[str]
    ops: list[tuple[int, Callable[..., object] | None, int]]
    while_ends_scan: bool
    budget: int
    pc: int = 0
    structured: Callable[..., int] | None = None

    def scan(self, env: PlcEnv) -> int:
        """Run one scan.

        Parameters
        ----------
        env : PlcEnv

        Returns
        -------
        int
            Operations executed in this scan.

        Raises
        ------
        PlcWatchdogError
            When the scan exceeds ``budget`` operations.
        """
        if self.structured is not None:
            own = getattr(env, "accessors", None)
            return self.structured(own if own is not None else lambda: accessors(env), env.cmd, env.send)
        return self.interpret(env)

    def interpret(self, env: PlcEnv) -> int:
        """Run one scan operation by operation: what :meth:`scan` does for a program with WHILE (the same arguments, count and errors)."""
        g, s, c, sd = env.get, env.set, env.cmd, env.send
        ops, n, pc, count = self.ops, len(self.ops), self.pc, 0
        while pc < n:
            count += 1
            if count > self.budget:
                self.pc = 0
                raise PlcWatchdogError(f"PLC scan exceeded {self.budget} operations (watchdog)")
            kind, fn, target = ops[pc]
            if kind == _ASSIGN:
                assert fn is not None
                fn(g, s, c, sd)
                pc += 1
            elif kind == _JUMP_FALSE:
                assert fn is not None
                pc = pc + 1 if fn(g) else target
            elif kind == _JUMP:
                pc = target
            else:  # ENDWHILE: back to the WHILE
                if self.while_ends_scan:
                    self.pc = target
                    return count
                pc = target
        self.pc = 0
        return count


#: One parsed statement: (what, kind or call, number, source): "set", "if", "while",
#: "else", "endif", "endwhile", "call" (CMD c / SEND sd).
_Item = tuple[str, str, int, str]


class Compiler:
    """A PLC program compiled line by line, as the card checks each line entered.

    :meth:`add` parses one line and takes it only if the whole line is
    valid (so a rejected line leaves the compiler as it was); :meth:`program`
    gives the compiled :class:`Program`. Entering n lines costs n line
    compilations, not n whole programs.

    Parameters
    ----------
    degrees, approx_tolerance
        As :func:`compile_program`.
    """

    def __init__(self, *, degrees: bool = True, approx_tolerance: float | None = None) -> None:
        self.degrees = degrees
        self.approx_tolerance = approx_tolerance
        self.lines: list[str] = []
        self.items: list[tuple[int, _Item]] = []
        self._open: list[tuple[str, int]] = []  # (IF|ELSE|WHILE, line)

    def add(self, text: str) -> None:
        """Compile one more line.

        Raises
        ------
        PlcError
            ERR003 for syntax the PMAC rejects, ERR009 for an ELSE/ENDIF/ENDWHILE
            without its IF/WHILE; the line is not taken.
        ValueError
            For ``~``/``!~`` without ``approx_tolerance``; the line is not taken.
        """
        ln = len(self.lines)
        ps = _Parser(_tokenize(text, ln), ln, self.degrees, self.approx_tolerance)
        items: list[_Item] = []
        opened = list(self._open)
        while ps.peek() is not None:
            kind, tok = ps.take()
            if kind == "var":
                if (t := ps.peek()) is not None and t[1] == "(":
                    raise ps.err("indirect addressing is not supported")
                ps.expect("=")
                items.append(("set", tok[0], int(tok[1:]), ps.expr()))
            elif tok in ("IF", "WHILE"):
                cond = ps.condition()
                if ps.peek() is not None:
                    raise ps.err(f"a PLC takes no statement after {tok} on the same line")
                opened.append((tok, ln))
                items.append((tok.lower(), "", 0, cond))
            elif tok == "ELSE":
                if not opened or opened[-1][0] != "IF":
                    raise PlcError(ERR_STRUCTURE, ln, "ELSE without IF")
                opened[-1] = ("ELSE", ln)
                items.append(("else", "", 0, ""))
            elif tok in ("ENDIF", "ENDI"):
                if not opened or opened[-1][0] not in ("IF", "ELSE"):
                    raise PlcError(ERR_STRUCTURE, ln, "ENDIF without IF")
                opened.pop()
                items.append(("endif", "", 0, ""))
            elif tok in ("ENDWHILE", "ENDW"):
                if not opened or opened[-1][0] != "WHILE":
                    raise PlcError(ERR_STRUCTURE, ln, "ENDWHILE without WHILE")
                opened.pop()
                items.append(("endwhile", "", 0, ""))
            elif tok in ("CMD", "SEND"):
                k, st = ps.take()
                if k != "str":
                    raise ps.err(f"{tok} needs a quoted string")
                items.append(("call", "c" if tok == "CMD" else "sd", 0, repr(st[1:-1])))
            else:
                raise ps.err(f"{tok!r} cannot start a statement")
        self.lines.append(text)
        self.items.extend((ln, it) for it in items)
        self._open = opened

    def program(self, *, while_ends_scan: bool = True, budget: int = 100_000) -> Program:
        """The compiled program.

        Raises
        ------
        PlcError
            ERR016 for an IF/WHILE never closed.
        """
        if self._open:
            what, ln = self._open[-1]
            raise PlcError(ERR_BAD_STRUCTURE_RUN, ln, f"{what} never closed")
        ns: dict[str, object] = {"_m": math, "_band": band, "_bor": bor, "_bxor": bxor, "_div": div,
                                 "_mod": mod, "_rad": math.radians, "_deg": math.degrees, "_f": finite}

        lambdas: list[str] = []  # compiled together, once: the ops hold their indices until then

        def lam(src: str, args: str) -> int:
            lambdas.append(f"lambda {args}: {src}")
            return len(lambdas) - 1

        ops: list[tuple[int, int | None, int]] = []
        stack: list[int] = []  # op index of the open IF/ELSE/WHILE
        for _, (what, kind, n, src) in self.items:
            if what == "set":
                ops.append((_ASSIGN, lam(f"s({kind!r},{n},_f({kind!r},{n},{src}))", "_g,s,c,sd"), 0))
            elif what == "call":
                ops.append((_ASSIGN, lam(f"{kind}({src})", "_g,s,c,sd"), 0))
            elif what in ("if", "while"):
                stack.append(len(ops))
                ops.append((_JUMP_FALSE, lam(src, "_g"), -1))
            elif what == "else":
                at = stack.pop()
                stack.append(len(ops))
                ops.append((_JUMP, None, -1))
                ops[at] = (ops[at][0], ops[at][1], len(ops))
            elif what == "endif":
                at = stack.pop()
                ops[at] = (ops[at][0], ops[at][1], len(ops))
            else:  # endwhile
                at = stack.pop()
                ops.append((_ENDWHILE, None, at))
                ops[at] = (ops[at][0], ops[at][1], len(ops))
        fns = eval(compile(f"({','.join(lambdas)},)", "<plc>", "eval"), ns) if lambdas else ()  # noqa: S307 - generated code
        compiled = [(kind, None if at is None else fns[at], target) for kind, at, target in ops]
        structured = None
        if len(ops) <= budget and not any(it[0] == "while" for _, it in self.items):
            structured = self._structured(ns)
        return Program(list(self.lines), compiled, while_ends_scan, budget, structured=structured)

    def _structured(self, ns: dict[str, object]) -> Callable[..., int]:
        """The scan as one function of (accessors, CMD, SEND): IF/ELSE as Python blocks.

        Each operation adds one to the count where the interpreter does: a
        statement, an IF's condition, the jump at an ELSE when the IF's
        block ran into it. After a CMD the accessors are taken again (a
        command may reset the card and its variables).
        """
        body = ["def _scan(_acc,c,sd):", " _P,_Q,_I,_sI,_gM,_sM=_acc()", " n=0"]
        depth = 1

        def put(line: str) -> None:
            body.append(" " * depth + line)

        def fast(src: str) -> str:
            return _READ.sub(lambda m: m.expand(_FAST_READ[m.group(1)]), src)

        for _, (what, kind, n, src) in self.items:
            if what == "set":
                put("n+=1")
                put(f"_v={fast(src)}")
                put(f"if _v-_v!=0.0: _f({kind!r},{n},_v)")
                put({"P": f"_P[{n}]=_v", "Q": f"_Q[{n}]=_v", "I": f"_sI({n},_v)", "M": f"_sM({n},_v)"}[kind])
            elif what == "call":
                put("n+=1")
                put(f"{kind}({src})")
                if kind == "c":
                    put("_P,_Q,_I,_sI,_gM,_sM=_acc()")
            elif what == "if":
                put("n+=1")
                put(f"if {fast(src)}:")
                depth += 1
                put("pass")
            elif what == "else":
                put("n+=1")
                depth -= 1
                put("else:")
                depth += 1
                put("pass")
            else:  # endif
                depth -= 1
        body.append(" return n")
        code: dict[str, object] = {}
        exec(compile("\n".join(body), "<plc>", "exec"), ns, code)  # noqa: S102 - generated code
        fn = code["_scan"]
        assert callable(fn)
        return fn


def compile_program(
    lines: list[str],
    *,
    degrees: bool = True,
    while_ends_scan: bool = True,
    budget: int = 100_000,
    approx_tolerance: float | None = None,
) -> Program:
    """Compile PLC program lines.

    Parameters
    ----------
    lines : list of str
        The program text (without ``OPEN PLC``/``CLOSE``).
    degrees : bool
        Trigonometric functions in degrees (I15 = 0) or radians.
    while_ends_scan : bool
        The WHILE rule, see :class:`Program` (True for PLC 1-31).
    budget : int
        Operations per scan before the watchdog error.
    approx_tolerance : float or None
        Tolerance of ``~``/``!~`` (not documented in the manual found).

    Returns
    -------
    Program

    Raises
    ------
    PlcError
        ERR003 for syntax the PMAC rejects, ERR009 for an ELSE/ENDIF/ENDWHILE
        without its IF/WHILE, ERR016 for an IF/WHILE never closed.
    """
    comp = Compiler(degrees=degrees, approx_tolerance=approx_tolerance)
    for text in lines:
        comp.add(text)
    return comp.program(while_ends_scan=while_ends_scan, budget=budget)
