"""Tests of the PMAC PLC language (forcectl.pmac.virtual.plc_lang)."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forcectl.pmac.follower import FollowerVariables, follower_program
from forcectl.pmac.virtual.plc_lang import (
    DictEnv,
    PlcError,
    PlcMathError,
    PlcWatchdogError,
    band,
    bor,
    bxor,
    compile_program,
    mod,
)


def run(lines: list[str], scans: int = 1, env: DictEnv | None = None, **kw: object) -> DictEnv:
    env = env or DictEnv()
    prog = compile_program(lines, **kw)  # type: ignore[arg-type]
    for _ in range(scans):
        prog.scan(env)
    return env


def value(expr: str, **kw: object) -> float:
    return run([f"P1={expr}"], **kw).get("P", 1)


# ------------------------------------------------------------ hand-worked programs


def test_counter_counts_one_per_scan() -> None:
    assert run(["P1=P1+1"], scans=7).get("P", 1) == 7


def test_jog_on_an_input_bit_through_a_bit_field_m_variable() -> None:
    env = DictEnv()
    env.define(11, "Y:$FFC2,3")  # one input bit: bit 3 of Y:$FFC2
    env.define(20, "X:$C000,8,4,S")  # 4-bit signed field, bits 8..11
    lines = ["IF (M11=1 AND P5=0)", 'CMD"#1J+"', "P5=1", "ENDIF", "IF (M11=0 AND P5=1)", 'CMD"#1J/"', "P5=0", "ENDIF", "M20=-3"]
    prog = compile_program(lines)
    prog.scan(env)
    assert env.commands == []
    env.memory[("Y", 0xFFC2)] = 0b1000  # input on
    prog.scan(env)
    prog.scan(env)  # edge-triggered: one command
    assert env.commands == ["#1J+"]
    env.memory[("Y", 0xFFC2)] = 0b0111  # other bits set, ours off
    prog.scan(env)
    assert env.commands == ["#1J+", "#1J/"]
    assert env.memory[("X", 0xC000)] == 0xD00  # -3 in 4 bits = 0b1101 at bit 8
    assert env.get("M", 20) == -3


def test_state_machine_steps_through_its_states() -> None:
    lines = [
        "IF (P10=0)",
        "P11=P11+1",
        "IF (P11!<3) P10=1",  # single-line IF is a motion-program form: rejected
        "ENDIF",
    ]
    with pytest.raises(PlcError) as e:
        compile_program(lines)
    assert e.value.code == "ERR003" and e.value.line == 2
    lines = [
        "IF (P10=0) ; counting",
        "  P11=P11+1",
        "  IF (P11!<3)",
        "    P10=1 P11=0",
        "  ENDIF",
        "ELSE",
        "  IF (P10=1)",
        '    SEND"done" P10=2',
        "  ENDIF",
        "ENDIF",
    ]
    env = DictEnv()
    prog = compile_program(lines)
    states = []
    for _ in range(6):
        prog.scan(env)
        states.append(env.get("P", 10))
    assert states == [0, 0, 1, 2, 2, 2]
    assert env.sent == ["done"]


def test_follower_program_parses_and_runs_like_its_law() -> None:
    for motor in (1, 3):
        v = FollowerVariables.of(motor)
        env = DictEnv()
        env.set("I", motor * 100 + 8, 96)
        env.set("P", v.alpha_p, 0.25)
        env.set("P", v.empty_p, -1e9)
        env.set("P", v.target_p, 10.0)
        env.set("P", v.watchdog_limit_p, 3)
        prog = compile_program(follower_program(motor))
        m = 0.0
        for _ in range(3):
            prog.scan(env)
            m = m + 0.25 * (10.0 * 96 * 32 - m)  # the follower's law, by hand
            assert env.get("M", v.m_variable) == pytest.approx(m)
            assert env.get("P", v.held_p) == 10.0
            assert env.get("P", v.target_p) == -1e9
        assert env.commands == [f"#{motor}K"]  # watchdog count reached 3


# ------------------------------------------------------------ precedence and operators


@pytest.mark.parametrize(
    ("expr", "expected"),
    [
        ("2+3*4", 14),
        ("2*3+4", 10),
        ("10-4-3", 3),  # left to right
        ("64/4/2", 8),
        ("-2*3", -6),
        ("-(2+3)*2", -10),
        ("2*-3", -6),
        ("1+6&3", 3),  # & binds like *
        ("6&3+1", 3),
        ("1|2*2", 5),
        ("8|1+1", 10),  # | and + same group, left to right: (8|1)+1
        ("8+1|1", 9),
        ("5^7-1", 1),
        ("7%4*2", 6),
        ("ABS(-3)*-2", -6),
        ("-ABS(-3)", -3),
        ("$F0|$4", 0xF4),
        ("(2+3)*(4-1)", 15),
    ],
)
def test_precedence(expr: str, expected: float) -> None:
    assert value(expr) == expected


def test_bitwise_examples_of_the_software_reference() -> None:
    # PMAC Software Reference pp.362-363 worked examples
    assert [band(3, x) for x in (1, 2, 3, 4, -3)] == [1, 2, 3, 0, 1]
    assert band(0.875, 1.75) == 0.75 and band(0.875, -1.75) == 0.25
    assert [bor(4, 3), bor(3, 2), bor(3, -3), bor(0.5, 0.375)] == [7, 3, -1, 0.875]
    assert [bxor(2, 1), bxor(2, 2), bxor(5, 7), bxor(0xAA, 0x55), bxor(3, -3), bxor(0.5, 0.875)] == [3, 0, 2, 0xFF, -2, 0.375]


def test_modulo() -> None:
    assert [mod(11, 4), mod(-11, 4), mod(11, -4), mod(-11, -4), mod(3, -2.5), mod(-3, -2.5), mod(5, 0)] == [3, 1, 3, -3, -2, 2, 0]


def test_division_by_zero_is_reported() -> None:
    with pytest.raises(PlcMathError):
        value("1/P9")


@pytest.mark.parametrize("degrees", [True, False])
def test_functions(degrees: bool) -> None:
    k = math.pi / 180 if degrees else 1.0
    a = 30.0 if degrees else 0.5
    cases = {
        f"SIN({a})": math.sin(a * k),
        f"COS({a})": math.cos(a * k),
        f"TAN({a})": math.tan(a * k),
        "ASIN(0.5)": math.asin(0.5) / k,
        "ACOS(0.5)": math.acos(0.5) / k,
        "ATAN(2)": math.atan(2) / k,
        "ABS(-2.5)": 2.5,
        "INT(2.7)": 2.0,
        "INT(-2.3)": -3.0,
        "SQRT(16)": 4.0,
        "EXP(1)": math.e,
        "LN(10)": math.log(10),
    }
    for expr, want in cases.items():
        assert value(expr, degrees=degrees) == pytest.approx(want, rel=1e-12), expr
    env = DictEnv()
    env.set("Q", 0, -1.0)  # ATAN2's cosine argument
    assert run(["P1=ATAN2(1)"], env=env, degrees=degrees).get("P", 1) == pytest.approx(math.atan2(1, -1) / k)


@pytest.mark.parametrize(
    ("cmp", "a", "b", "want"),
    [
        ("=", 2, 2, 1), ("=", 2, 3, 0), ("!=", 2, 3, 1), ("!=", 2, 2, 0),
        ("<", 1, 2, 1), ("<", 2, 2, 0), (">", 3, 2, 1), (">", 2, 2, 0),
        ("!<", 2, 2, 1), ("!<", 1, 2, 0), ("!>", 2, 2, 1), ("!>", 3, 2, 0),
        ("~", 2, 2.05, 1), ("~", 2, 2.2, 0), ("!~", 2, 2.2, 1), ("!~", 2, 2.05, 0),
    ],
)
def test_comparisons(cmp: str, a: float, b: float, want: int) -> None:
    env = run([f"IF ({a}{cmp}{b})", "P1=1", "ENDIF"], approx_tolerance=0.1)
    assert env.get("P", 1) == want


def test_approx_needs_a_tolerance() -> None:
    with pytest.raises(ValueError, match="approx_tolerance"):
        compile_program(["IF (P1~1)", "ENDIF"])


def test_and_binds_tighter_than_or() -> None:
    # 1=1 OR (1=0 AND 1=0) is true; (1=1 OR 1=0) AND 1=0 would be false
    assert run(["IF (1=1 OR 1=0 AND 1=0)", "P1=1", "ENDIF"]).get("P", 1) == 1
    assert run(["IF (1=0 AND 1=1 OR 1=0)", "P1=1", "ELSE", "P1=2", "ENDIF"]).get("P", 1) == 2


# ------------------------------------------------------------ WHILE in the two modes


WHILE_PROG = ["P2=P2+1", "WHILE (P1<3)", "P1=P1+1", "ENDWHILE", "P3=P3+1"]


def test_background_while_ends_the_scan_and_resumes_at_the_while() -> None:
    env = DictEnv()
    prog = compile_program(WHILE_PROG, while_ends_scan=True)
    seen = []
    for _ in range(5):
        prog.scan(env)
        seen.append((env.get("P", 1), env.get("P", 2), env.get("P", 3)))
    # scan 1: P2=1, P1=1, end; scans 2,3 resume at WHILE; scan 4 falls through
    assert seen == [(1, 1, 0), (2, 1, 0), (3, 1, 0), (3, 1, 1), (3, 2, 2)]


def test_looping_while_completes_within_one_scan() -> None:
    env = run(WHILE_PROG, scans=1, while_ends_scan=False)
    assert (env.get("P", 1), env.get("P", 2), env.get("P", 3)) == (3, 1, 1)


def test_runaway_while_is_caught_as_a_watchdog() -> None:
    prog = compile_program(["WHILE (1=1)", "P1=P1+1", "ENDWHILE"], while_ends_scan=False, budget=500)
    env = DictEnv()
    with pytest.raises(PlcWatchdogError):
        prog.scan(env)
    # the same program in background mode is one pass per scan, never a runaway
    prog = compile_program(["WHILE (1=1)", "P1=P1+1", "ENDWHILE"], while_ends_scan=True, budget=500)
    env = DictEnv()
    for _ in range(1000):
        prog.scan(env)
    assert env.get("P", 1) == 1000


# ------------------------------------------------------------ errors


@pytest.mark.parametrize(
    ("lines", "code", "line"),
    [
        (["P1=P2+"], "ERR003", 0),
        (["P1=1", "P1==2"], "ERR003", 1),
        (["P1=FOO(2)"], "ERR003", 0),
        (["IF ((P1>-20) AND (P1<20))", "ENDIF"], "ERR003", 0),  # User Manual p.162
        (["P(P1)=3"], "ERR003", 0),
        (["P1=P(P2)"], "ERR003", 0),
        (["IF (P1)", "ENDIF"], "ERR003", 0),
        (['CMD #1K'], "ERR003", 0),
        (["P1=2 ("], "ERR003", 0),
        (["ENDIF"], "ERR009", 0),
        (["P1=1", "ELSE"], "ERR009", 1),
        (["IF (P1=1)", "ENDWHILE"], "ERR009", 1),
        (["WHILE (P1=1)", "P1=1"], "ERR016", 0),
    ],
)
def test_syntax_errors(lines: list[str], code: str, line: int) -> None:
    with pytest.raises(PlcError) as e:
        compile_program(lines)
    assert (e.value.code, e.value.line) == (code, line)


def test_comments_case_and_strings() -> None:
    env = run(["p1 = 2 ; a comment ; more", 'cmd"#1j=0;x"  ; the ; in the string stays'])
    assert env.get("P", 1) == 2 and env.commands == ["#1j=0;x"]


# ------------------------------------------------------------ property tests against a reference

# Reference: an expression tree rendered to PMAC text and evaluated directly
# from the precedence table (functions > unary minus > * / % & > + - | ^),
# with explicit parentheses only where the table requires them.

_LEVEL = {"+": 1, "-": 1, "|": 1, "^": 1, "*": 2, "/": 2, "%": 2, "&": 2}
_REF = {
    "+": lambda a, b: a + b, "-": lambda a, b: a - b,
    "*": lambda a, b: a * b, "/": lambda a, b: a / b,
    "%": lambda a, b: a % b,  # tree only uses positive integer divisors
    "&": lambda a, b: float(int(a) & int(b)), "|": lambda a, b: float(int(a) | int(b)),
    "^": lambda a, b: float(int(a) ^ int(b)),
}


def tree(rng: random.Random, depth: int) -> tuple:
    if depth == 0 or rng.random() < 0.25:
        return ("leaf", rng.randint(0, 9) if rng.random() < 0.6 else ("P", rng.randint(1, 4)))
    r = rng.random()
    if r < 0.1:
        return ("neg", tree(rng, depth - 1))
    if r < 0.2:
        return ("abs", tree(rng, depth - 1))
    op = rng.choice(list(_LEVEL))
    return (op, tree(rng, depth - 1), tree(rng, depth - 1))


def render(t: tuple, env: dict[int, int]) -> tuple[str, int, float]:
    """(text, precedence level of the text, reference value); integers only."""
    if t[0] == "leaf":
        v = t[1]
        if isinstance(v, tuple):
            return f"P{v[1]}", 9, float(env[v[1]])
        return str(v), 9, float(v)
    if t[0] == "abs":
        s, _, v = render(t[1], env)
        return f"ABS({s})", 9, abs(v)
    if t[0] == "neg":
        s, lv, v = render(t[1], env)
        return (f"-{s}" if lv >= 3 else f"-({s})"), 3, -v
    op = t[0]
    ls, ll, lv = render(t[1], env)
    rs, rl, rv = render(t[2], env)
    lvl = _LEVEL[op]
    if op in ("/", "%") and rv <= 0:
        rs, rl, rv = "7", 9, 7.0
    if ll < lvl:
        ls = f"({ls})"
    if rl <= lvl:  # left-to-right: a right operand of the same level needs parentheses
        rs = f"({rs})"
    if op in "&|^" and (lv != int(lv) or rv != int(rv) or abs(lv) > 2**40 or abs(rv) > 2**40):
        return f"{ls}+0*{rs}", 1, lv  # keep the bitwise reference integral
    return f"{ls}{op}{rs}", lvl, _REF[op](lv, rv)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1))
def test_random_expressions_match_the_reference(seed: int) -> None:
    rng = random.Random(seed)
    pvals = {n: rng.randint(-20, 20) for n in range(1, 5)}
    t = tree(rng, 4)
    text, _, want = render(t, pvals)
    if not math.isfinite(want) or abs(want) > 1e12:
        return
    env = DictEnv()
    for n, v in pvals.items():
        env.set("P", n, v)
    got = run([f"P9={text}"], env=env).get("P", 9)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-9), text


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1), st.booleans())
def test_random_programs_match_a_reference_interpreter(seed: int, ends_scan: bool) -> None:
    rng = random.Random(seed)
    # program: straight assignments, IF/ELSE blocks, a bounded WHILE counter
    lines: list[str] = []
    ref: list[tuple] = []
    for _ in range(rng.randint(1, 6)):
        r = rng.random()
        a, b, c = rng.randint(1, 4), rng.randint(1, 4), rng.randint(-3, 3)
        if r < 0.5:
            lines.append(f"P{a}=P{b}+{c}" if c >= 0 else f"P{a}=P{b}-{-c}")
            ref.append(("set", a, b, c))
        elif r < 0.8:
            k = rng.randint(-5, 5)
            lines += [f"IF (P{a}<{k} OR P{b}=P{a})" if k >= 0 else f"IF (P{a}<-{-k} OR P{b}=P{a})", f"P{b}=P{b}+1", "ELSE", f"P{a}=P{a}-1", "ENDIF"]
            ref.append(("if", a, b, k))
        else:
            lim = rng.randint(0, 4)
            lines += [f"WHILE (P5<{lim})", "P5=P5+1", "P6=P6+P5", "ENDWHILE", "P5=0"]
            ref.append(("while", lim))
    scans = rng.randint(1, 5)
    v = {n: 0.0 for n in range(1, 7)}
    # reference interpreter: resume points as (item index, in-while flag)
    resume = 0
    for _ in range(scans):
        i = resume
        resume = 0
        while i < len(ref):
            item = ref[i]
            if item[0] == "set":
                v[item[1]] = v[item[2]] + item[3]
            elif item[0] == "if":
                _, a, b, k = item
                if v[a] < k or v[b] == v[a]:
                    v[b] += 1
                else:
                    v[a] -= 1
            else:
                lim = item[1]
                stop = False
                while v[5] < lim:
                    v[5] += 1
                    v[6] += v[5]
                    if ends_scan:
                        resume, stop = i, True
                        break
                if stop:
                    break
                v[5] = 0.0
            i += 1
    env = run(lines, scans=scans, while_ends_scan=ends_scan)
    assert {n: env.get("P", n) for n in v} == v, lines


# ------------------------------------------------------------ the structured scan against the interpreter


def _nested_program(rng: random.Random, depth: int = 0) -> list[str]:
    """Random statements with nested IF/ELSE blocks, P/Q/I/M writes, CMD and SEND, no WHILE."""
    out: list[str] = []
    for _ in range(rng.randint(1, 4)):
        r = rng.random()
        a, b = rng.randint(1, 3), rng.randint(1, 3)
        kind = rng.choice("PPQIM")
        n = {"P": a, "Q": a, "I": 900 + a, "M": 10 + a}[kind]
        if r < 0.45:
            op = rng.choice(["+", "-", "*", "/", "%", "&"])
            out.append(f"{kind}{n}=P{b}{op}Q{a}+M1{b}")
        elif r < 0.55:
            out.append(rng.choice(['CMD"#1K"', 'SEND"HI"']))
        elif r < 0.6:
            out.append(f"{kind}{n}=1/P{b}")  # may divide by zero: the scan's fault
        elif depth < 3:
            out.append(f"IF (P{a}<Q{b} AND M1{a}!=0 OR P{b}=1)")
            out += _nested_program(rng, depth + 1)
            if rng.random() < 0.6:
                out.append("ELSE")
                out += _nested_program(rng, depth + 1)
            out.append("ENDIF")
    return out


def _one_scan(scan, env: DictEnv) -> tuple[str, int]:  # type: ignore[no-untyped-def]
    try:
        return "ok", scan(env)
    except ArithmeticError as e:
        return type(e).__name__, -1


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=150, deadline=None)
def test_the_structured_scan_does_what_the_interpreter_does(seed: int) -> None:
    rng = random.Random(seed)
    lines = _nested_program(rng)
    prog = compile_program(lines)
    assert prog.structured is not None, lines
    defs = {11: rng.choice(["X:$C000,0,8,S", "Y:$C001,4,12,U", "D:$0028"]), 12: rng.choice(["Y:$C001,4,12,U", "D:$0029"]), 13: "X:$C002,0,24,S"}
    envs = []
    for _ in range(2):
        env = DictEnv()
        for k, text in defs.items():
            env.define(k, text)
        envs.append(env)
    seeds = [rng.uniform(-3, 3) for _ in range(6)]
    for e in envs:
        for i, x in enumerate(seeds[:3], 1):
            e.set("P", i, float(round(x)))
            e.set("Q", i, x)
    for _ in range(4):
        got = _one_scan(prog.scan, envs[0])
        want = _one_scan(prog.interpret, envs[1])
        assert got == want, lines
        assert envs[0].vars == envs[1].vars and envs[0].memory == envs[1].memory, lines
        assert envs[0].commands == envs[1].commands and envs[0].sent == envs[1].sent, lines


def test_a_program_with_while_or_over_budget_is_interpreted() -> None:
    assert compile_program(["WHILE (P1<3)", "P1=P1+1", "ENDWHILE"]).structured is None
    assert compile_program(["P1=P1+1"] * 5, budget=4).structured is None
    prog = compile_program(["P1=P1+1"] * 5, budget=4)
    with pytest.raises(PlcWatchdogError):
        prog.scan(DictEnv())


def test_a_write_of_no_pmac_number_is_the_scans_fault_in_both_forms() -> None:
    huge = "*".join(["1000000000"] * 40)  # 1e360: inf in a double
    for lines in ([f"P1={huge}"], ["IF (P2=0)", f"M5={huge}", "ENDIF"], ["WHILE (P3<1)", "P3=1", f"Q1={huge}", "ENDWHILE"]):
        prog = compile_program(lines)
        with pytest.raises(PlcMathError, match="not a number the PMAC holds"):
            prog.scan(DictEnv())
