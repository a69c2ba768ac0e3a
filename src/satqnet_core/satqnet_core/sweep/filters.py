"""Safe filter expressions over config keys and derived quantities (:class:`Filter`).

Parsed with :mod:`ast` and evaluated by a small interpreter: comparisons,
arithmetic and ``and``/``or``/``not`` over literal numbers, strings and
booleans; nothing is ever passed to ``eval``.

The interpreter is bounded, so that a filter is refused rather than left to
hang or to fill the memory: at most :data:`MAX_FILTER_CHARS` characters,
:data:`MAX_FILTER_NODES` syntax nodes nested :data:`MAX_FILTER_DEPTH` deep,
exponents of at most :data:`_MAX_EXPONENT`, integers of at most
:data:`MAX_INT_BITS` bits, strings and tuples of at most
:data:`MAX_SEQUENCE_LEN` items, and :data:`FILTER_TIME_BUDGET_S` seconds
per evaluation.
"""

import ast
import difflib
import math
import operator
import time

from .. import config as config_mod
from ..errors import ConfigError

__all__ = ["Filter", "parse_filter", "filter_names", "DERIVED_NAMES", "MAX_FILTER_CHARS", "MAX_FILTER_NODES",
           "MAX_FILTER_DEPTH", "MAX_INT_BITS", "MAX_SEQUENCE_LEN", "FILTER_TIME_BUDGET_S"]

DERIVED_NAMES = ("n_satellites", "n_terminals", "n_planes", "n_epochs")


_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.FloorDiv: operator.floordiv, ast.Mod: operator.mod,
           ast.Pow: operator.pow}
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos, ast.Not: operator.not_}
_CMPOPS = {ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Lt: operator.lt, ast.LtE: operator.le,
           ast.Gt: operator.gt, ast.GtE: operator.ge,
           ast.In: lambda a, b: a in b, ast.NotIn: lambda a, b: a not in b}
_MAX_EXPONENT = 64  # keeps `2 ** 10 ** 10` from hanging the expansion
MAX_FILTER_CHARS = 2000
MAX_FILTER_NODES = 500
MAX_FILTER_DEPTH = 50
MAX_INT_BITS = 4096  # (((9**64)**64)**64)**64 would need 3.3e7 bits
MAX_SEQUENCE_LEN = 10_000  # 'a' * 10**10 would need 10 GB
FILTER_TIME_BUDGET_S = 1.0


def _size_error(text, what):
    return ConfigError("sweep filter", text, f"{what} (a bounded expression: integers of at most {MAX_INT_BITS} "
                                             f"bits, strings and lists of at most {MAX_SEQUENCE_LEN} items)")


def _check_operands(op, left, right, text):
    """Refuse an operation whose result would pass the size limits, before computing it."""
    ints = all(isinstance(v, int) and not isinstance(v, bool) for v in (left, right))
    seq = (str, tuple)
    if isinstance(op, ast.Pow):
        if not isinstance(right, (int, float)) or abs(right) > _MAX_EXPONENT:
            raise ConfigError("sweep filter", text, f"exponents of at most {_MAX_EXPONENT}")
        if ints and right > 0 and left.bit_length() * right > MAX_INT_BITS:
            raise _size_error(text, "a power that fits")
    elif isinstance(op, ast.Mult):
        if ints and left.bit_length() + right.bit_length() > MAX_INT_BITS:
            raise _size_error(text, "a product that fits")
        for a, b in ((left, right), (right, left)):
            if isinstance(a, seq) and isinstance(b, int) and len(a) * max(b, 0) > MAX_SEQUENCE_LEN:
                raise _size_error(text, "a repetition that fits")
    elif isinstance(op, ast.Add):
        if isinstance(left, seq) and isinstance(right, seq) and len(left) + len(right) > MAX_SEQUENCE_LEN:
            raise _size_error(text, "a concatenation that fits")
    elif isinstance(op, ast.Mod) and isinstance(left, str):
        raise ConfigError("sweep filter", text, "% on numbers only (no string formatting)")


def _dotted(node):
    """``a.b.c`` of a Name/Attribute chain, or None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
        return ".".join(reversed(parts))
    return None


def _known_names():
    names = {f"{sect}.{key}" for sect, keys in config_mod.DEFAULTS.items() for key in keys}
    return names | set(DERIVED_NAMES)


class Filter:
    """A parsed filter expression (comparisons, arithmetic, and/or/not).

    Names are config keys by dotted name (``service.terminals``) and the
    derived quantities of :data:`DERIVED_NAMES`. Only literal numbers,
    strings, booleans and tuples/lists of them, arithmetic (+ - * / // % **),
    comparisons (== != < <= > >= in, not in) and ``and``/``or``/``not`` are
    allowed: nothing is ever passed to ``eval``.
    """

    def __init__(self, text, tree, names):
        self.text = text
        self._tree = tree
        self.names = frozenset(names)

    def __repr__(self):
        return f"Filter({self.text!r})"

    def evaluate(self, names):
        """True when the point given by ``names`` (dotted name -> value) passes."""
        self._deadline = time.perf_counter() + FILTER_TIME_BUDGET_S
        value = self._eval(self._tree.body, names)
        if not isinstance(value, bool):
            raise ConfigError("sweep filter", self.text, "an expression that yields true or false")
        return value

    def _eval(self, node, names):
        if time.perf_counter() > self._deadline:
            raise ConfigError("sweep filter", self.text, f"an expression evaluated within {FILTER_TIME_BUDGET_S:g} s")
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, (ast.Tuple, ast.List)):
            return tuple(self._eval(e, names) for e in node.elts)
        if isinstance(node, (ast.Name, ast.Attribute)):
            name = _dotted(node)
            if name not in names:
                raise ConfigError("sweep filter", self.text,
                                  f"names defined for every point ({name} is not set on this one)")
            return names[name]
        if isinstance(node, ast.UnaryOp):
            try:
                return _UNARY[type(node.op)](self._eval(node.operand, names))
            except TypeError as exc:
                raise ConfigError("sweep filter", self.text, f"a sign on numbers ({exc})") from None
        if isinstance(node, ast.BinOp):
            left, right = self._eval(node.left, names), self._eval(node.right, names)
            _check_operands(node.op, left, right, self.text)
            try:
                value = _BINOPS[type(node.op)](left, right)
            except (TypeError, ZeroDivisionError, OverflowError, ValueError) as exc:
                raise ConfigError("sweep filter", self.text, f"arithmetic on numbers ({exc})") from None
            if isinstance(value, complex) or (isinstance(value, float) and math.isnan(value)):
                raise ConfigError("sweep filter", self.text, "arithmetic with real results")
            return value
        if isinstance(node, ast.BoolOp):
            if isinstance(node.op, ast.And):
                return all(self._eval(v, names) for v in node.values)
            return any(self._eval(v, names) for v in node.values)
        if isinstance(node, ast.Compare):
            left = self._eval(node.left, names)
            for op, comp in zip(node.ops, node.comparators):
                right = self._eval(comp, names)
                try:
                    ok = _CMPOPS[type(op)](left, right)
                except TypeError as exc:
                    raise ConfigError("sweep filter", self.text, f"comparable operands ({exc})") from None
                if not ok:
                    return False
                left = right
            return True
        raise ConfigError("sweep filter", self.text, "comparisons and arithmetic only")  # unreachable after parse


def _check_shape(tree, text):
    """Node count and nesting depth, measured without recursion."""
    count, stack = 0, [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        count += 1
        if depth > MAX_FILTER_DEPTH:
            raise ConfigError("sweep filter", text, f"an expression nested at most {MAX_FILTER_DEPTH} deep")
        if count > MAX_FILTER_NODES:
            raise ConfigError("sweep filter", text, f"an expression of at most {MAX_FILTER_NODES} terms")
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))


def _check_node(node, text):
    ok_types = (ast.Expression, ast.Constant, ast.Tuple, ast.List, ast.Name, ast.Attribute, ast.Load,
                ast.UnaryOp, ast.BinOp, ast.BoolOp, ast.Compare, ast.And, ast.Or,
                *_BINOPS, *_UNARY, *_CMPOPS)
    for sub in ast.walk(node):
        if not isinstance(sub, ok_types):
            raise ConfigError("sweep filter", text,
                              f"comparisons and arithmetic over config keys only (found {type(sub).__name__})")
        if isinstance(sub, ast.Constant) and not isinstance(sub.value, (int, float, str, bool)):
            raise ConfigError("sweep filter", text, "number, string or boolean literals")
        if isinstance(sub, ast.Attribute) and _dotted(sub) is None:
            raise ConfigError("sweep filter", text, "dotted config names such as service.terminals")


def _collect_names(node, out):
    """Dotted names of the outermost Name/Attribute chains under ``node``."""
    stack = [node]
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Name, ast.Attribute)):
            out.add(_dotted(node))
        else:
            stack.extend(ast.iter_child_nodes(node))


def parse_filter(text):
    """Parse and check a filter expression (see :class:`Filter`).

    Raises
    ------
    ConfigError
        On a syntax error, a construct other than those allowed, or an
        unknown name (naming the expression).
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigError("sweep filter", text, "an expression such as \"n_satellites <= 5000\"")
    if len(text) > MAX_FILTER_CHARS:
        raise ConfigError("sweep filter", text, f"an expression of at most {MAX_FILTER_CHARS} characters")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ConfigError("sweep filter", text, f"a valid expression ({exc.msg})") from None
    except (RecursionError, MemoryError):
        raise ConfigError("sweep filter", text, f"an expression nested at most {MAX_FILTER_DEPTH} deep") from None
    _check_shape(tree, text)
    _check_node(tree, text)
    names = set()
    _collect_names(tree.body, names)
    known = _known_names()
    for name in sorted(names):
        if name not in known:
            close = difflib.get_close_matches(name, sorted(known), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError("sweep filter", text,
                              f"names among config keys (section.key) and {', '.join(DERIVED_NAMES)}; "
                              f"unknown: {name}{hint}")
    return Filter(text, tree, names)


def filter_names(cfg):
    """Dotted name -> value of a (resolved) config, plus the derived quantities.

    Parameters
    ----------
    cfg : dict
        A resolved config (or a raw one merged onto the defaults).

    Returns
    -------
    dict
        ``section.key`` for every scalar key, and ``n_satellites`` (N_sat),
        ``n_terminals`` (N_sat * T), ``n_planes`` (all shells) and
        ``n_epochs`` (K) where they can be computed.
    """
    names = {}
    for sect, keys in cfg.items():
        if not isinstance(keys, dict):
            continue
        for key, value in keys.items():
            if isinstance(value, (bool, int, float, str)):
                names[f"{sect}.{key}"] = value
    try:
        c = cfg["constellation"]
        if c.get("shells"):
            names["n_planes"] = int(sum(s["planes"] for s in c["shells"]))
        else:
            names["n_planes"] = int(c["planes"])
        names["n_satellites"] = config_mod.n_satellites(cfg)
        names["n_terminals"] = names["n_satellites"] * int(cfg["service"]["terminals"])
    except (KeyError, TypeError, ValueError):
        pass
    try:
        names["n_epochs"] = config_mod.n_epochs(cfg)
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        pass
    return names
