"""`curate --where`: a predicate over the candidate columns, and nothing else.

Polars SQL runs whole queries: a subquery such as `source IN (SELECT column_1 FROM read_csv('/etc/passwd'))`
would read any file while the expression is being built. So the text is parsed here first, by a small
grammar that only knows a predicate:

    expr      := or
    or        := and (OR and)*
    and       := not (AND not)*
    not       := NOT not | test
    test      := sum [ (= | == | != | <> | < | <= | > | >=) sum
                     | IS [NOT] (NULL | TRUE | FALSE)
                     | [NOT] IN ( literal, ... )
                     | [NOT] BETWEEN sum AND sum
                     | [NOT] (LIKE | ILIKE) string ]
    sum       := product ((+ | -) product)*
    product   := unary ((* | / | %) unary)*
    unary     := (- | +) unary | atom
    atom      := number | string | TRUE | FALSE | NULL | column | function ( expr, ... ) | ( expr )

Columns must be candidate columns; functions come from a short list of scalar ones (no table
functions, no subqueries, no casts). What Polars receives is not the user's text but the parsed tree
written out again (every identifier quoted, every string re-quoted), so nothing the parser did not
understand can reach Polars SQL. Messages quote the predicate (the user's own text), never data.
"""

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from core.errors import ActivescaleError

MAX_LENGTH = 10_000
MAX_DEPTH = 64  # nesting of parentheses and operators (bounds the parser's recursion)
# Scalar functions Polars SQL knows, by how many arguments each takes (low, high).
FUNCTIONS = {
    "abs": (1, 1),
    "ceil": (1, 1),
    "floor": (1, 1),
    "round": (1, 2),
    "sqrt": (1, 1),
    "greatest": (1, 16),
    "least": (1, 16),
    "coalesce": (1, 16),
    "lower": (1, 1),
    "upper": (1, 1),
    "length": (1, 1),
    "char_length": (1, 1),
    "starts_with": (2, 2),
    "ends_with": (2, 2),
    "array_contains": (2, 2),
    "array_length": (1, 1),
}
KEYWORDS = {"and", "or", "not", "in", "is", "null", "true", "false", "between", "like", "ilike"}
# Words of a query rather than a predicate: named in the message, so the refusal says why.
QUERY_WORDS = {"select", "from", "join", "union", "with", "values", "table", "exists", "cast", "case", "over"}
COMPARISONS = {"=": "=", "==": "=", "!=": "!=", "<>": "!=", "<": "<", "<=": "<=", ">": ">", ">=": ">="}

_TOKEN = re.compile(
    r"""\s*(?:
      (?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
    | (?P<string>'(?:[^']|'')*')
    | (?P<quoted>"(?:[^"]|"")+")
    | (?P<word>[A-Za-z_][A-Za-z0-9_]*)
    | (?P<op><=|>=|<>|!=|==|[=<>+\-*/%(),])
    )""",
    re.VERBOSE,
)


class WhereError(ActivescaleError, ValueError):
    """A --where text that is not a predicate over the candidate columns."""


@dataclass(frozen=True)
class Token:
    kind: str  # number | string | quoted | word | op | end
    text: str
    at: int  # character offset in the predicate


def tokens(text: str) -> list[Token]:
    out: list[Token] = []
    at = 0
    while True:
        while at < len(text) and text[at].isspace():
            at += 1
        if at == len(text):
            return [*out, Token("end", "", at)]
        if text.startswith("--", at) or text.startswith("/*", at):
            raise WhereError(f"--where {text!r}: comments are not accepted (at character {at + 1})")
        match = _TOKEN.match(text, at)
        if not match or match.end() == at:
            raise WhereError(f"--where {text!r}: unexpected {text[at]!r} at character {at + 1}")
        kind = match.lastgroup
        out.append(Token(kind, match.group(kind), match.start(kind)))
        at = match.end()


def _number(text: str) -> str:
    """A number as every SQL reads it: `.5` → `0.5`, `5.` → `5.0`, `1.E3` → `1.0e3`."""
    mantissa, e, exponent = text.lower().partition("e")
    if mantissa.startswith("."):
        mantissa = "0" + mantissa
    if mantissa.endswith("."):
        mantissa += "0"
    return mantissa + e + exponent


def _string(value: str) -> str:
    return "'" + value.replace("'", "''") + "'"


class _Parser:
    """Recursive descent over the grammar above; every method returns canonical SQL text."""

    def __init__(self, text: str, columns: Iterable[str]) -> None:
        self.text = text
        self.columns = set(columns)
        self.toks = tokens(text)
        self.pos = 0
        self.depth = 0
        self.used: set[str] = set()

    # -- tokens ------------------------------------------------------------------------------------

    def fail(self, problem: str, tok: Token | None = None) -> WhereError:
        tok = tok or self.peek()
        where = "at the end" if tok.kind == "end" else f"at character {tok.at + 1}"
        return WhereError(f"--where {self.text!r}: {problem} ({where})")

    def peek(self, ahead: int = 0) -> Token:
        return self.toks[min(self.pos + ahead, len(self.toks) - 1)]

    def word(self, ahead: int = 0) -> str | None:
        tok = self.peek(ahead)
        return tok.text.lower() if tok.kind == "word" else None

    def take(self) -> Token:
        tok = self.peek()
        self.pos += 1
        return tok

    def accept_word(self, *words: str) -> bool:
        if self.word() in words:
            self.pos += 1
            return True
        return False

    def expect_op(self, op: str) -> None:
        tok = self.take()
        if tok.kind != "op" or tok.text != op:
            raise self.fail(f"expected {op!r}, found {tok.text or 'nothing'!r}", tok)

    def nested(self) -> "_Parser":
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self.fail(f"nested more than {MAX_DEPTH} deep")
        return self

    def __enter__(self) -> "_Parser":
        return self

    def __exit__(self, *exc: object) -> None:
        self.depth -= 1

    # -- grammar -----------------------------------------------------------------------------------

    def predicate(self) -> str:
        out = self.expr()
        if self.peek().kind != "end":
            tok = self.peek()
            raise self.fail(f"unexpected {tok.text!r} after a complete predicate", tok)
        return out

    def expr(self) -> str:
        with self.nested():
            parts = [self.conjunction()]
            while self.accept_word("or"):
                parts.append(self.conjunction())
            return parts[0] if len(parts) == 1 else "(" + " OR ".join(parts) + ")"

    def conjunction(self) -> str:
        parts = [self.negation()]
        while self.accept_word("and"):
            parts.append(self.negation())
        return parts[0] if len(parts) == 1 else "(" + " AND ".join(parts) + ")"

    def negation(self) -> str:
        if self.accept_word("not"):
            with self.nested():
                return f"(NOT {self.negation()})"
        return self.test()

    def test(self) -> str:
        left = self.sum()
        tok = self.peek()
        if tok.kind == "op" and tok.text in COMPARISONS:
            self.pos += 1
            return f"({left} {COMPARISONS[tok.text]} {self.sum()})"
        if self.accept_word("is"):
            negated = " NOT" if self.accept_word("not") else ""
            value = self.word()
            if value not in ("null", "true", "false"):
                raise self.fail("IS [NOT] takes NULL, TRUE or FALSE")
            self.pos += 1
            return f"({left} IS{negated} {value.upper()})"
        negated = ""
        if self.word() == "not" and self.word(1) in ("in", "between", "like", "ilike"):
            self.pos += 1
            negated = "NOT "
        if self.accept_word("in"):
            return f"({left} {negated}IN ({', '.join(self.literal_list())}))"
        if self.accept_word("between"):
            low = self.sum()
            if not self.accept_word("and"):
                raise self.fail("BETWEEN wants 'low AND high'")
            return f"({left} {negated}BETWEEN {low} AND {self.sum()})"
        for op in ("like", "ilike"):
            if self.accept_word(op):
                pattern = self.take()
                if pattern.kind != "string":
                    raise self.fail(f"{op.upper()} takes a quoted pattern", pattern)
                return f"({left} {negated}{op.upper()} {_string(self.unquote(pattern))})"
        if negated:
            raise self.fail("NOT here must be followed by IN, BETWEEN, LIKE or ILIKE")
        return left

    def literal_list(self) -> list[str]:
        self.expect_op("(")
        if self.word() in QUERY_WORDS:
            raise self.fail("IN takes a list of values, not a subquery")
        values = [self.literal()]
        while self.peek().text == "," and self.peek().kind == "op":
            self.pos += 1
            values.append(self.literal())
        self.expect_op(")")
        return values

    def literal(self) -> str:
        sign = ""
        if self.peek().kind == "op" and self.peek().text in "+-":
            sign = "-" if self.take().text == "-" else ""
        tok = self.take()
        if tok.kind == "number":
            return sign + _number(tok.text)
        if not sign and tok.kind == "string":
            return _string(self.unquote(tok))
        if not sign and tok.kind == "word" and tok.text.lower() in ("null", "true", "false"):
            return tok.text.upper()
        raise self.fail("IN takes a list of numbers or quoted strings", tok)

    def sum(self) -> str:
        return self.binary(self.product, "+-")

    def product(self) -> str:
        return self.binary(self.unary, "*/%")

    def binary(self, operand: Callable[[], str], ops: str) -> str:
        """A left-associative chain of one precedence level, written flat: `(a - b + c)` (not nested
        parentheses, which would run into Polars SQL's own recursion limit on a long chain)."""
        parts = [operand()]
        while self.peek().kind == "op" and self.peek().text in ops:
            parts += [self.take().text, operand()]
        return parts[0] if len(parts) == 1 else "(" + " ".join(parts) + ")"

    def unary(self) -> str:
        tok = self.peek()
        if tok.kind == "op" and tok.text in ("-", "+"):
            self.pos += 1
            with self.nested():
                operand = self.unary()
            return f"(-{operand})" if tok.text == "-" else operand
        return self.atom()

    def atom(self) -> str:
        tok = self.take()
        if tok.kind == "number":
            return _number(tok.text)
        if tok.kind == "string":
            return _string(self.unquote(tok))
        if tok.kind == "op" and tok.text == "(":
            if self.word() in QUERY_WORDS:
                raise self.fail("subqueries are not accepted: --where is a predicate over the clip columns")
            inner = self.expr()
            self.expect_op(")")
            return inner
        if tok.kind == "quoted":
            return self.column(tok.text[1:-1].replace('""', '"'), tok)
        if tok.kind == "word":
            name = tok.text.lower()
            if name in ("null", "true", "false"):
                return name.upper()
            if self.peek().kind == "op" and self.peek().text == "(":
                return self.call(name, tok)
            if name in QUERY_WORDS:
                raise self.fail(f"{tok.text.upper()} is not accepted: --where is a predicate over the columns", tok)
            if name in KEYWORDS:
                raise self.fail(f"unexpected {tok.text.upper()}", tok)
            return self.column(tok.text, tok)
        raise self.fail(f"expected a column, a value or '(', found {tok.text or 'nothing'!r}", tok)

    def call(self, name: str, tok: Token) -> str:
        if name not in FUNCTIONS:
            raise self.fail(
                f"function {tok.text}() is not accepted (only {', '.join(sorted(FUNCTIONS))}; "
                "no table functions or subqueries)",
                tok,
            )
        self.expect_op("(")
        args = []
        if not (self.peek().kind == "op" and self.peek().text == ")"):
            args.append(self.expr())
            while self.peek().kind == "op" and self.peek().text == ",":
                self.pos += 1
                args.append(self.expr())
        self.expect_op(")")
        low, high = FUNCTIONS[name]
        if not low <= len(args) <= high:
            wanted = str(low) if low == high else f"{low} to {high}"
            raise self.fail(f"{name}() takes {wanted} argument(s), got {len(args)}", tok)
        return f"{name.upper()}({', '.join(args)})"

    def column(self, name: str, tok: Token) -> str:
        if name not in self.columns:
            raise self.fail(f"no column {name!r} (columns: {', '.join(sorted(self.columns))})", tok)
        self.used.add(name)
        return '"' + name.replace('"', '""') + '"'

    def unquote(self, tok: Token) -> str:
        return tok.text[1:-1].replace("''", "'")


def canonical_predicate(text: str, columns: Iterable[str]) -> str:
    """The predicate `text` written out again as canonical Polars SQL, or a `WhereError` saying what
    is not accepted (a subquery, a table function, an unknown column or function, bad syntax)."""
    if len(text) > MAX_LENGTH:
        raise WhereError(f"--where: {len(text)} characters; at most {MAX_LENGTH}")
    if not text.strip():
        raise WhereError("--where: empty predicate")
    return _Parser(text, columns).predicate()
