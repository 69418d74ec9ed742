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
"""

import re
from dataclasses import dataclass
from typing import Callable

from epc_hil.errors import ConfigError

MAX_LENGTH = 4096  # characters: a real condition is a line; this is a hundred comparisons
MAX_DEPTH = 32

_TOKEN = re.compile(
    r"\s*(?:(?P<num>\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_.]*)|(?P<op><=|>=|==|!=|[<>()+\-*/])|(?P<bad>\S))"
)
_COMPARE = {
    "<": lambda a, b: b - a,
    "<=": lambda a, b: b - a,
    ">": lambda a, b: a - b,
    ">=": lambda a, b: a - b,
    "==": lambda a, b: -abs(a - b),
    "!=": lambda a, b: abs(a - b),
}
_STRICT = {"<", ">", "!="}  # a zero margin is false for these, true for the others
_KEYWORDS = {"and", "or", "not", "abs"}

Value = Callable[[object], float]  # reads one number from a run's sample


class ConditionError(ConfigError):
    """A condition does not parse or names an unknown variable; the message says where."""


@dataclass(frozen=True)
class Condition:
    """A compiled condition: ``holds(sample)``, ``evaluate(sample)`` (whether it holds, and
    its margin) and the names it reads."""

    text: str
    names: tuple[str, ...]
    _eval: Callable[[object], tuple[bool, float]]

    def holds(self, sample) -> bool:
        return self._eval(sample)[0]

    def evaluate(self, sample) -> tuple[bool, float]:
        return self._eval(sample)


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
    def __init__(self, text: str, resolve: Callable[[str], Value]):
        self.toks, self.i, self.resolve, self.names = _tokens(text), 0, resolve, []
        self.depth = 0
        self.close, self.logical = _groups(self.toks)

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

    def parse(self):
        node = self.expr()
        if self.peek() is not None:
            raise ConditionError(f"unexpected {self.peek()!r} after a complete condition")
        return node

    def expr(self):
        return self._chain("or", self.conjunction, _either)

    def conjunction(self):
        return self._chain("and", self.negation, _both)

    def _chain(self, keyword, operand, combine):
        """``operand (keyword operand)*``, evaluated in a loop: a long chain is no deep stack."""
        nodes = [operand()]
        while self.peek() == keyword:
            self.take()
            nodes.append(operand())
        if len(nodes) == 1:
            return nodes[0]

        def chain(s):
            result = nodes[0](s)
            for node in nodes[1:]:
                result = combine(result, node(s))
            return result

        return chain

    def negation(self):
        if self.peek() == "not":
            self.take()
            self.deeper()
            inner = self.negation()
            self.depth -= 1
            return lambda s: _negate(inner(s))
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
        margin, strict = _COMPARE[op], op in _STRICT

        def compare(s):
            m = margin(left(s), right(s))  # NaN if an operand is: then neither > nor >= holds
            return (m > 0.0 if strict else m >= 0.0), m

        return compare

    def sum(self):
        return self._terms(("+", "-"), self.product)

    def product(self):
        return self._terms(("*", "/"), self.factor)

    def _terms(self, ops, operand):
        """``operand (op operand)*`` left to right, evaluated in a loop."""
        first, rest = operand(), []
        while self.peek() in ops:
            rest.append((_ARITHMETIC[self.take()], operand()))
        if not rest:
            return first

        def terms(s):
            value = first(s)
            for op, node in rest:
                value = op(value, node(s))
            return value

        return terms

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
            inner = self.factor()
            return lambda s: -inner(s)
        if tok == "(":
            node = self.sum()
            self.take(")")
            return node
        self.take("(")
        node = self.sum()
        self.take(")")
        return lambda s: abs(node(s))

    def _atom(self, tok):
        if tok[0].isdigit() or tok[0] == ".":
            value = float(tok)
            return lambda s: value
        if tok in _KEYWORDS or not (tok[0].isalpha() or tok[0] == "_"):
            raise ConditionError(f"expected a number or a variable, found {tok!r}")
        if tok not in self.names:
            self.names.append(tok)
        return self.resolve(tok)


def _both(a, b):
    if a[1] != a[1] or b[1] != b[1]:
        return False, float("nan")  # undefined stays undefined, whichever side it is on
    return a[0] and b[0], min(a[1], b[1])


def _either(a, b):
    if a[1] != a[1] or b[1] != b[1]:
        return False, float("nan")
    return a[0] or b[0], max(a[1], b[1])


def _negate(a):
    return (not a[0]) and a[1] == a[1], -a[1]


def _divide(a, b):
    # A condition must never stop a run: x / 0 reads as an infinite value of the right sign.
    return a / b if b != 0.0 else (float("inf") if a >= 0.0 else float("-inf"))


_ARITHMETIC = {"+": lambda a, b: a + b, "-": lambda a, b: a - b, "*": lambda a, b: a * b, "/": _divide}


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
    root = parser.parse()
    return Condition(text, tuple(parser.names), root)
