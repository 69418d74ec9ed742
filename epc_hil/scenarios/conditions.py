"""Conditions such as ``x_pst > 0.010 and p_ch < 2e5``, parsed by a tiny grammar, never eval'd.

Grammar (lowest precedence first)::

    expr       := conjunction ("or" conjunction)*
    conjunction:= negation ("and" negation)*
    negation   := "not" negation | "(" expr ")" | comparison
    comparison := sum OP sum              OP: < <= > >= == !=
    sum        := product (("+" | "-") product)*
    product    := factor (("*" | "/") factor)*
    factor     := NUMBER | NAME | "-" factor | "abs" "(" sum ")" | "(" sum ")"

Names are resolved when the condition is compiled, against the variables a run offers
(``epc_hil.scenarios.variables``); an unknown name is an error then, not in the middle of a run.
A compiled condition gives, besides true/false, a *margin*: how far it is from flipping
(``b - a`` for ``a < b``; the smaller of two for ``and``, the larger for ``or``), which lets a
passed ``never`` report its closest approach. A comparison of a NaN (a plant or sensor that
produced no number) has a NaN margin and does not hold; the expectations fail on it.

A condition is at most ``MAX_LENGTH`` characters and nests at most ``MAX_DEPTH`` deep (``not``,
parentheses, ``abs``, unary minus): parsing and evaluating it costs time linear in its length
and a bounded stack, so a file that passes ``epc-hil scenarios check`` cannot fail mid-run.

The parse is compiled to one Python function of the sample (per result wanted), straight-line
code of temporaries, since a period evaluates every waiting condition and a tree of small
calls cost several times the arithmetic. The generated code holds only the grammar's
operators and names the parser made up; the numbers and the variables' readers are bound to
those names, so nothing of the condition's text is ever run. A reader that carries ``code``
(the resolver's own expression of the sample ``s`` for the same read, never text of the
condition) is written in place of its call.
"""

import functools
import math
import re
from dataclasses import dataclass, field
from typing import Callable

from epc_hil.errors import ConfigError

MAX_LENGTH = 4096  # characters: a real condition is a line; this is a hundred comparisons
MAX_DEPTH = 32

_TOKEN = re.compile(
    r"\s*(?:(?P<num>\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_.]*)|(?P<op><=|>=|==|!=|[<>()+\-*/])|(?P<bad>\S))"
)
_COMPARE = {  # the margin of a comparison: how far it is from flipping
    "<": "{b} - {a}",
    "<=": "{b} - {a}",
    ">": "{a} - {b}",
    ">=": "{a} - {b}",
    "==": "-abs({a} - {b})",
    "!=": "abs({a} - {b})",
}
_STRICT = {"<", ">", "!="}  # a zero margin is false for these, true for the others
_KEYWORDS = {"and", "or", "not", "abs"}

Value = Callable[[object], float]  # reads one number from a run's sample (and may carry its ``code``)


class ConditionError(ConfigError):
    """A condition does not parse or names an unknown variable; the message says where."""


@dataclass(frozen=True)
class _Code:
    """A parsed condition as code: the statements that evaluate it (a function body of the
    sample ``s``), the names they leave whether it holds, its margin and the values of the
    variables in, and the objects bound to the other names they use."""

    body: str
    holds: str
    margin: str
    values: str  # "v1, v3, ": the values of Condition.names, in that order
    bound: dict

    def function(self, tail: str, scope: dict) -> Callable:
        """A function of the sample ``s``: the condition's statements, then ``tail`` (function
        body lines, of the caller's own code, where ``{holds}``, ``{margin}`` and ``{values}``
        stand for those names), with ``scope`` bound besides the condition's names."""
        if scope.keys() & self.bound.keys():
            raise ValueError(f"names of the condition's code in the scope: {sorted(scope.keys() & self.bound.keys())}")
        source = f"def f(s):\n{self.body}" + tail.format(holds=self.holds, margin=self.margin, values=self.values)
        scope = {**self.bound, **scope}
        exec(_compiled(source), scope)
        return scope["f"]


@dataclass(frozen=True)
class Condition:
    """A compiled condition: ``holds(sample)``, ``evaluate(sample)`` (whether it holds, and
    its margin), ``reading(sample)`` (both, and the values of ``names`` in that order) and the
    names it reads. Each is one generated function of the sample; ``function`` makes others,
    the condition's code followed by the caller's."""

    text: str
    names: tuple[str, ...]
    holds: Callable[[object], bool]
    evaluate: Callable[[object], tuple[bool, float]]
    reading: Callable[[object], tuple[bool, float, tuple[float, ...]]]
    code: _Code = field(repr=False, compare=False)

    def function(self, tail: str, **scope) -> Callable:
        """A function of the sample ``s`` that evaluates the condition, then runs ``tail``: a
        block of function body lines (indented four spaces) in which ``{holds}``, ``{margin}``
        and ``{values}`` (a tuple's items, "a, b, ") stand for the condition's results, and
        the names of ``scope`` are bound (none may be of the form the parser makes up:
        ``c1``, ``r2``; ``_divide``, ``nan``). For a caller that does more per sample than read
        the condition: one call instead of two, no tuple made where it needs none."""
        return self.code.function(tail, scope)


def _tokens(text: str) -> list[str]:
    out, pos, end = [], 0, len(text.rstrip())
    while pos < end:
        m = _TOKEN.match(text, pos)
        if m.lastgroup == "bad":
            raise ConditionError(f"unexpected character {m.group('bad')!r} at column {m.start('bad') + 1}")
        out.append(m.group(m.lastgroup))
        pos = m.end()
    return out


def _groups(toks: list[str]) -> tuple[dict[int, int], set[int]]:
    """For each "(" its ")" (by token index), and the groups holding a comparison or a keyword
    at their own level; one pass, so that telling conditions from terms stays linear."""
    close, logical, open_at = {}, set(), []
    for j, tok in enumerate(toks):
        if tok == "(":
            open_at.append(j)
        elif tok == ")" and open_at:
            close[open_at.pop()] = j
        elif open_at and (tok in _COMPARE or tok in ("and", "or", "not")):
            logical.add(open_at[-1])
    return close, logical


class _Parser:
    """Parses the tokens and writes the condition as straight-line Python, one statement per
    node in evaluation order (every operand of ``and`` and ``or`` is evaluated, as the margin
    needs): terms as temporaries ``v<n>``, conditions as ``h<n>`` (holds) and ``m<n>``
    (margin). Each variable is read once, by its reader's ``code`` or by its reader bound to a
    name ``r<n>``; numbers are bound to names ``c<n>``: no text of the condition reaches the
    generated code."""

    def __init__(self, text: str, resolve: Callable[[str], Value]):
        self.toks, self.i, self.resolve, self.names = _tokens(text), 0, resolve, []
        self.depth = 0
        self.close, self.logical = _groups(self.toks)
        self.lines: list[str] = []
        self.bound: dict[str, object] = {"_divide": _divide, "nan": math.nan}
        self.read: dict[str, str] = {}  # variable -> the temporary holding its value
        self._n = 0

    def _new(self, prefix: str) -> str:
        self._n += 1
        return f"{prefix}{self._n}"

    def _let(self, code: str) -> str:
        name = self._new("v")
        self.lines.append(f"{name} = {code}")
        return name

    def deeper(self):
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise ConditionError(f"nested more than {MAX_DEPTH} deep")

    def peek(self):
        return self.toks[self.i] if self.i < len(self.toks) else None

    def take(self, expected=None):
        tok = self.peek()
        if tok is None and expected is None:
            raise ConditionError("the condition ends too early")
        if expected is not None and tok != expected:
            raise ConditionError(f"expected {expected!r}, found {tok or 'the end'!r}")
        self.i += 1
        return tok

    def parse(self) -> tuple[str, str]:
        node = self.expr()
        if self.peek() is not None:
            raise ConditionError(f"unexpected {self.peek()!r} after a complete condition")
        return node

    def expr(self):
        return self._chain("or", self.conjunction, "or", ">")

    def conjunction(self):
        return self._chain("and", self.negation, "and", "<")

    def _chain(self, keyword, operand, join, better):
        """``operand (keyword operand)*``, folded left to right: every operand is evaluated, and
        an undefined (NaN) margin on either side makes the result undefined and false. The
        margin is the larger (``better`` ">") or the smaller ("<") of the two, as ``max`` and
        ``min`` pick it (the second only if strictly better), without their call."""
        h, m = operand()
        while self.peek() == keyword:
            self.take()
            h2, m2 = operand()
            h3, m3 = self._new("h"), self._new("m")
            self.lines += [f"if {m} != {m} or {m2} != {m2}:",
                           f"    {h3}, {m3} = False, nan",
                           "else:",
                           f"    {h3}, {m3} = {h} {join} {h2}, {m2} if {m2} {better} {m} else {m}"]
            h, m = h3, m3
        return h, m

    def negation(self):
        if self.peek() == "not":
            self.take()
            self.deeper()
            h, m = self.negation()
            self.depth -= 1
            h2, m2 = self._new("h"), self._new("m")
            self.lines += [f"{h2} = (not {h}) and {m} == {m}", f"{m2} = -{m}"]
            return h2, m2
        if self.peek() == "(" and self._parenthesised_condition():
            self.take("(")
            self.deeper()
            node = self.expr()
            self.depth -= 1
            self.take(")")
            return node
        return self.comparison()

    def _parenthesised_condition(self) -> bool:
        """Whether the "(" opening here encloses a condition rather than an arithmetic term:
        a comparison or a keyword at its own level, or a group that is only another such
        group (``((a < b))``)."""
        i = self.i
        while i not in self.logical:
            inner = i + 1
            if self.toks[inner:inner + 1] != ["("] or self.close.get(inner) != self.close.get(i, -1) - 1:
                return False
            i = inner
        return True

    def comparison(self):
        left = self.sum()
        op = self.peek()
        if op not in _COMPARE:
            raise ConditionError(f"expected a comparison (< <= > >= == !=), found {op or 'the end'!r}")
        self.take()
        right = self.sum()
        if self.peek() in _COMPARE:
            raise ConditionError("chained comparisons are not supported: join them with 'and'")
        h, m = self._new("h"), self._new("m")
        # A NaN operand gives a NaN margin: then neither > nor >= holds.
        self.lines += [f"{m} = {_COMPARE[op].format(a=left, b=right)}",
                       f"{h} = {m} {'>' if op in _STRICT else '>='} 0.0"]
        return h, m

    def sum(self):
        return self._terms(("+", "-"), self.product)

    def product(self):
        return self._terms(("*", "/"), self.factor)

    def _terms(self, ops, operand):
        """``operand (op operand)*`` left to right."""
        value = operand()
        while self.peek() in ops:
            op = self.take()
            right = operand()
            # A condition must never stop a run: x / 0 reads as an infinite value of the right sign.
            value = self._let(f"_divide({value}, {right})" if op == "/" else f"{value} {op} {right}")
        return value

    def factor(self):
        tok = self.take()
        if tok in ("-", "(", "abs"):
            self.deeper()
            node = self._compound(tok)
            self.depth -= 1
            return node
        return self._atom(tok)

    def _compound(self, tok):
        if tok == "-":
            return self._let(f"-{self.factor()}")
        if tok == "(":
            node = self.sum()
            self.take(")")
            return node
        self.take("(")
        node = self.sum()
        self.take(")")
        return self._let(f"abs({node})")

    def _atom(self, tok):
        if tok[0].isdigit() or tok[0] == ".":
            name = self._new("c")
            self.bound[name] = float(tok)
            return name
        if tok in _KEYWORDS or not (tok[0].isalpha() or tok[0] == "_"):
            raise ConditionError(f"expected a number or a variable, found {tok!r}")
        if tok not in self.read:
            reader = self.resolve(tok)
            self.names.append(tok)
            code = getattr(reader, "code", None)
            if code is None:  # a reader the code cannot inline: called by the name bound to it
                name = self._new("r")
                self.bound[name] = reader
                code = f"{name}(s)"
            self.read[tok] = self._let(code)
        return self.read[tok]

    def code(self, h: str, m: str) -> _Code:
        body = "".join(f"    {line}\n" for line in self.lines)
        return _Code(body, h, m, "".join(f"{self.read[n]}, " for n in self.names), dict(self.bound))


@functools.lru_cache(maxsize=512)
def _compiled(source: str):
    """Compiled once per shape of condition and use: the runs of a campaign compile the same ones."""
    return compile(source, "<condition>", "exec")


def _divide(a, b):
    return a / b if b != 0.0 else (math.inf if a >= 0.0 else -math.inf)


def compile_condition(text: str, resolve: Callable[[str], Value]) -> Condition:
    """Parse ``text``; ``resolve(name)`` gives a reader of the named variable or raises KeyError."""
    if not isinstance(text, str) or not text.strip():
        raise ConditionError("a condition must be a non-empty string")
    if len(text) > MAX_LENGTH:
        raise ConditionError(f"{len(text)} characters, longer than the {MAX_LENGTH} a condition may have")

    def checked(name: str) -> Value:
        try:
            return resolve(name)
        except KeyError:
            raise ConditionError(f"undefined variable {name!r}") from None

    parser = _Parser(text, checked)
    code = parser.code(*parser.parse())
    return Condition(text, tuple(parser.names), code.function("    return {holds}\n", {}),
                     code.function("    return {holds}, {margin}\n", {}),
                     code.function("    return {holds}, {margin}, ({values})\n", {}), code)
