"""The law, translated: a compiled law's Python source to one C99 function.

A compiled law (the ``kernel`` of a :class:`~maglev_control.controllers.Controller`)
is written once, in a small subset of Python that numba compiles; this module reads
*that same source* (``kernel.py_func``) with :mod:`ast` and writes C from it, so the
C and the numba law cannot drift apart: there is no second description to keep in
step. The subset is what the laws use:

* the lane loop ``for r in range(cmd.shape[0]):`` around the whole body (the C
  function handles one lane: one levitation point);
* reads ``p[ROW, r]`` (parameters), ``s[ROW, r]`` (state), ``y[0|1|2, r]`` (gap,
  second channel, current), ``ref[r]``, ``t``; writes ``s[ROW, r]``, ``sig[ROW, r]``,
  ``cmd[r]``; ``ROW`` a constant expression (module constants fold) or, for ``p``
  only, an integer expression of loop counters;
* scalar locals (double, integer or boolean, inferred as numba does: a name assigned
  both an integer and a float is a float), ``if``/``elif``/``else``, ``for k in
  range(...)``, ``while``, ``break``, ``continue``, ``x if c else y``, ``and``/``or``/
  ``not``, comparisons (chained too), ``+ - * /`` (``/`` is true division);
* calls of ``min``/``max`` (Python's order semantics: ``min(a, b)`` is ``b < a ? b :
  a``, as numba compiles it), ``abs``, ``int``, ``float``, the ``math`` functions of
  :data:`LIBM`, and other numba ``njit`` functions, which become ``static`` C
  functions translated the same way (their ``return`` statements included).

Anything else raises :class:`ExportError` naming the construct and its line. The
arithmetic is written in Python's evaluation order with every binary operation
parenthesised, so a C compiler without floating-point contraction
(``-ffp-contract=off``, no fast-math) performs the same IEEE operations, in the
same order, as the numba law.
"""

from __future__ import annotations

import ast
import inspect
import math
import re
import textwrap
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigurationError

__all__ = ["ExportError", "LawLayout", "TranslatedLaw", "translate_law", "LIBM", "EXACT_MATH"]


class ExportError(ConfigurationError):
    """A controller that cannot be exported to C, or an export that cannot be written
    (names the construct, value or path)."""


#: ``math`` functions the C gets from libm (their results may differ from numba's by
#: the libraries' rounding: the harness bounds it in ULPs)
LIBM = {"tanh": "tanh", "exp": "exp", "log": "log", "sin": "sin", "cos": "cos", "tan": "tan",
        "atan": "atan", "atan2": "atan2", "sinh": "sinh", "cosh": "cosh", "expm1": "expm1",
        "log1p": "log1p", "pow": "pow", "hypot": "hypot"}
#: ``math`` functions that IEEE 754 defines exactly (correctly rounded or exact)
EXACT_MATH = {"sqrt": "sqrt", "fabs": "fabs", "copysign": "copysign"}
#: ``math`` functions that return an integer in Python and numba (int64 there)
INT_MATH = {"floor": "floor", "ceil": "ceil", "trunc": "trunc"}

#: C99's keywords (and names a C++ compiler of the header would refuse)
C_KEYWORDS = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
    "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
    "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch",
    "typedef", "union", "unsigned", "void", "volatile", "while", "_Bool", "_Complex",
    "_Imaginary", "bool", "class", "delete", "new", "private", "public", "template", "this",
    "operator", "namespace", "true", "false"}
_C_RESERVED = C_KEYWORDS | {
    "main",
    # the generated function's own names
    "st", "prm", "sig", "P_", "cmd_", "t_s", "gap_m", "velocity_m_s", "acceleration_m_s2",
    "current_A",
    "reference_m", "NULL", "int64_t", "INT64_C", "labs", "abs",
} | {f + suffix for f in (*LIBM.values(), *EXACT_MATH.values(), *INT_MATH.values())
     for suffix in ("", "f")}

F, I, B = "f", "i", "b"  # double, integer, boolean


def _unify(a: str, b: str) -> str:
    if F in (a, b):
        return F
    if I in (a, b):
        return I
    return B


@dataclass(frozen=True)
class LawLayout:
    """Names of a law's rows in C: parameters, state, signals (one C identifier each)
    and the name of the second measured channel's argument.

    Parameters
    ----------
    params : tuple of str
        C names of the packed parameter rows, in row order.
    state : tuple of str
        C names of the state rows.
    signals : tuple of str
        C names of the signal rows.
    channel_2 : str
        Name of the step function's second measurement argument: ``"velocity_m_s"``
        (default) or ``"acceleration_m_s2"``.
    """

    params: tuple[str, ...]
    state: tuple[str, ...]
    signals: tuple[str, ...]
    channel_2: str = "velocity_m_s"


@dataclass
class TranslatedLaw:
    """The C of one law: the step function's body, the static helpers it calls, and
    what the translation found out."""

    body: str
    helpers: list[str]
    #: the libm functions the emitted C calls (set by ``_c99.emit`` from the text it
    #: writes: a helper that is never emitted does not count)
    libm: set[str] = field(default_factory=set)
    dynamic_params: bool = False
    uses_time: bool = False
    writes_signals: set[int] = field(default_factory=set)
    writes_state: set[int] = field(default_factory=set)


def _source_tree(func: Any) -> tuple[ast.FunctionDef, dict[str, Any], str, int]:
    py = getattr(func, "py_func", func)
    try:
        src = textwrap.dedent(inspect.getsource(py))
        first = inspect.getsourcelines(py)[1]
        where = inspect.getsourcefile(py) or "<unknown>"
    except (OSError, TypeError) as exc:
        raise ExportError(f"the source of {getattr(py, '__name__', py)!r} is not available "
                          f"({exc}): a law can only be exported from its source file") from exc
    mod = ast.parse(src)
    fdef = next((n for n in mod.body if isinstance(n, ast.FunctionDef)), None)
    if fdef is None:
        raise ExportError(f"{where}: no function definition found for {py.__name__!r}")
    return fdef, py.__globals__, where, first - 1


class _Translator:
    def __init__(self, func: Any, ctype: str, helpers: dict[str, tuple[str, str, str]],
                 law: TranslatedLaw, *, layout: LawLayout | None = None,
                 arg_types: tuple[str, ...] | None = None) -> None:
        self.fdef, self.globals, self.file, self.line0 = _source_tree(func)
        self.fname = self.fdef.name
        self.ctype = ctype
        self.helpers = helpers  # python name -> (C name, C definition)
        self.law = law
        self.layout = layout
        self.arg_types = arg_types
        self.locals: dict[str, str] = {}
        self.lane: str | None = None
        self.args = [a.arg for a in self.fdef.args.args]
        self.ret_types: list[str] = []
        self.n_loops = 0
        self.hidden: list[str] = []

    # ---- diagnostics -----------------------------------------------------------------
    def fail(self, node: ast.AST, what: str) -> ExportError:
        line = self.line0 + getattr(node, "lineno", 1)
        return ExportError(f"{self.file}:{line}: in {self.fname!r}: {what} cannot be "
                           f"exported to C (the law's subset is described in "
                           f"maglev_control.export._translate)")

    # ---- names and constants ---------------------------------------------------------
    def cname(self, name: str) -> str:
        return f"v_{name}" if name in _C_RESERVED or name.startswith(("mc_", "mcf_", "v_")) \
            else name

    def const(self, node: ast.AST) -> Any:
        """The value of a constant expression (module constants fold), else None."""
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, bool)):
            return node.value
        if isinstance(node, ast.Name) and node.id not in self.locals and node.id not in self.args:
            v = self.globals.get(node.id)
            if isinstance(v, (int, float, bool)):
                return v
            return None
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and self.globals.get(node.value.id) is math and node.attr in ("pi", "e", "tau"):
            return getattr(math, node.attr)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            v = self.const(node.operand)
            return None if v is None else (-v if isinstance(node.op, ast.USub) else +v)
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub, ast.Mult)):
            a, b = self.const(node.left), self.const(node.right)
            if a is None or b is None:
                return None
            return {ast.Add: a + b, ast.Sub: a - b, ast.Mult: a * b}[type(node.op)]
        return None

    def literal(self, v: Any, node: ast.AST | None = None) -> tuple[str, str]:
        if isinstance(v, bool):
            return ("1" if v else "0"), B
        if isinstance(v, int):
            if not -2**63 < v < 2**63:
                raise self.fail(node or self.fdef, f"the integer {v} (beyond int64)")
            return f"INT64_C({v})" if abs(v) > 2**31 - 1 else str(v), I
        if not math.isfinite(v):
            raise self.fail(node or self.fdef, f"the constant {v!r} (no C literal)")
        if self.ctype == "float" and abs(v) > 3.4028234663852886e38:
            raise self.fail(node or self.fdef, f"the constant {v!r} (beyond float32)")
        text = repr(float(v))
        if "e" not in text and "." not in text:
            text += ".0"
        return (text + "f" if self.ctype == "float" else text), F

    # ---- types -------------------------------------------------------------------------
    def c_of(self, t: str) -> str:
        return self.ctype if t == F else ("int64_t" if t == I else "int")

    def infer_locals(self, body: list[ast.stmt]) -> None:
        """numba's unification, by fixed point: a name's type is the union of what is
        assigned to it (integer and float give float)."""
        for _ in range(8):
            before = dict(self.locals)
            for node in ast.walk(ast.Module(body=body, type_ignores=[])):
                if isinstance(node, ast.Assign) and len(node.targets) == 1 \
                        and isinstance(node.targets[0], ast.Name):
                    self._bind(node.targets[0].id, node.value)
                elif isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Name):
                    self._bind(node.target.id, ast.BinOp(node.target, node.op, node.value))
                elif isinstance(node, ast.For) and isinstance(node.target, ast.Name) \
                        and node.target.id != self.lane:
                    self.locals[node.target.id] = I
            if self.locals == before:
                return

    def _bind(self, name: str, value: ast.AST) -> None:
        try:
            t = self.expr(value, dry=True)[1]
        except _Unknown:
            return
        old = self.locals.get(name)
        self.locals[name] = t if old is None else _unify(old, t)

    # ---- expressions -------------------------------------------------------------------
    def expr(self, node: ast.AST, dry: bool = False) -> tuple[str, str]:
        v = self.const(node)
        if v is not None:
            return self.literal(v, node)
        if isinstance(node, ast.Name):
            return self.name(node, dry)
        if isinstance(node, ast.Subscript):
            return self.load(node)
        if isinstance(node, ast.BinOp):
            return self.binop(node, dry)
        if isinstance(node, ast.UnaryOp):
            a, ta = self.expr(node.operand, dry)
            if isinstance(node.op, ast.Not):
                return f"(!{a})", B
            if isinstance(node.op, ast.USub):
                return f"(-{a})", (I if ta == B else ta)
            if isinstance(node.op, ast.UAdd):
                return a, ta
            raise self.fail(node, f"the operator {type(node.op).__name__}")
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            parts = [self.expr(x, dry) for x in node.values]
            for (code, t), x in zip(parts, node.values, strict=True):
                if t != B:
                    raise self.fail(x, "'and'/'or' on a value that is not a boolean "
                                       f"({code})")
            return "(" + op.join(c for c, _ in parts) + ")", B
        if isinstance(node, ast.Compare):
            ops = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
                   ast.NotEq: "!="}
            left = self.expr(node.left, dry)[0]
            terms = []
            for op, right in zip(node.ops, node.comparators, strict=True):
                if type(op) not in ops:
                    raise self.fail(node, f"the comparison {type(op).__name__}")
                r = self.expr(right, dry)[0]
                terms.append(f"({left} {ops[type(op)]} {r})")
                left = r
            return (terms[0] if len(terms) == 1 else "(" + " && ".join(terms) + ")"), B
        if isinstance(node, ast.IfExp):
            c, tc = self.expr(node.test, dry)
            a, ta = self.expr(node.body, dry)
            b, tb = self.expr(node.orelse, dry)
            t = _unify(ta, tb)
            return f"({self.truth(c, tc)} ? {self.cast(a, ta, t)} : {self.cast(b, tb, t)})", t
        if isinstance(node, ast.Call):
            return self.call(node, dry)
        if isinstance(node, ast.Attribute):
            raise self.fail(node, f"the attribute '{ast.unparse(node)}'")
        raise self.fail(node, f"the expression '{ast.unparse(node)}'")

    def truth(self, code: str, t: str) -> str:
        return code if t != F else f"({code} != 0.0)"

    def cast(self, code: str, t: str, to: str) -> str:
        if t == I and to == F and re.fullmatch(r"-?[0-9]+", code):
            return code + (".0f" if self.ctype == "float" else ".0")  # an integer literal
        return code if t == to or (to == I and t == B) else f"(({self.c_of(to)}){code})"

    def name(self, node: ast.Name, dry: bool) -> tuple[str, str]:
        n = node.id
        if self.layout is not None and n == self.args[3]:
            self.law.uses_time = True
            return "t_s", F
        if n in self.locals:
            return self.cname(n), self.locals[n]
        if self.layout is None and n in self.args:
            return self.cname(n), self.arg_types[self.args.index(n)]
        if dry:
            raise _Unknown(n)
        raise self.fail(node, f"the name {n!r} (not a local, an argument or a numeric "
                              f"module constant)")

    def binop(self, node: ast.BinOp, dry: bool) -> tuple[str, str]:
        ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
        if type(node.op) not in ops:
            raise self.fail(node, f"the operator '{ast.unparse(node)}' "
                                  f"({type(node.op).__name__})")
        a, ta = self.expr(node.left, dry)
        b, tb = self.expr(node.right, dry)
        if isinstance(node.op, ast.Div):
            return f"({self.cast(a, ta, F)} / {self.cast(b, tb, F)})", F
        t = _unify(_unify(ta, tb), I)
        return f"({self.cast(a, ta, t)} {ops[type(node.op)]} {self.cast(b, tb, t)})", t

    def call(self, node: ast.Call, dry: bool) -> tuple[str, str]:
        if node.keywords:
            raise self.fail(node, "a call with keyword arguments")
        fn = node.func
        args = [self.expr(a, dry) for a in node.args]
        if isinstance(fn, ast.Attribute) and isinstance(fn.value, ast.Name) \
                and self.globals.get(fn.value.id) is math:
            name = fn.attr
            suffix = "f" if self.ctype == "float" else ""
            if name in INT_MATH:
                if len(args) != 1:
                    raise self.fail(node, f"math.{name} of {len(args)} arguments")
                (c, t), = args
                return f"((int64_t){INT_MATH[name]}{suffix}({self.cast(c, t, F)}))", I
            if name in EXACT_MATH or name in LIBM:
                cfun = (EXACT_MATH.get(name) or LIBM[name]) + ("f" if self.ctype == "float"
                                                               else "")
                return f"{cfun}(" + ", ".join(self.cast(c, t, F) for c, t in args) + ")", F
            raise self.fail(node, f"math.{name}")
        if not isinstance(fn, ast.Name):
            raise self.fail(node, f"the call '{ast.unparse(node)}'")
        name = fn.id
        if name in ("min", "max") and name not in self.globals:
            if len(args) < 2:
                raise self.fail(node, f"{name}() of fewer than two numbers")
            code, t = args[0]
            for c2, t2 in args[1:]:
                tt = _unify(_unify(t, t2), I)
                helper = f"mc_{name}" + ("i" if tt == I else "")
                code, t = f"{helper}({self.cast(code, t, tt)}, {self.cast(c2, t2, tt)})", tt
            return code, t
        if name in ("abs", "int", "float") and name not in self.globals and len(args) != 1:
            raise self.fail(node, f"{name}() of {len(args)} arguments")
        if name == "abs" and name not in self.globals:
            (c, t), = args
            return (f"fabs{'f' if self.ctype == 'float' else ''}({c})", F) if t == F \
                else (f"mc_iabs({c})", I)
        if name == "int" and name not in self.globals:
            (c, t), = args
            return f"((int64_t)({c}))", I
        if name == "float" and name not in self.globals:
            (c, t), = args
            return self.cast(c, t, F), F
        target = self.globals.get(name)
        if target is not None and hasattr(target, "py_func"):
            return self.helper(name, target, tuple(t for _, t in args), dry, args)
        raise self.fail(node, f"the call of {name!r} (not a numba function, min, max, abs, "
                              f"int, float or math.*)")

    def helper(self, name: str, target: Any, types: tuple[str, ...], dry: bool,
               args: list[tuple[str, str]]) -> tuple[str, str]:
        py = getattr(target, "py_func", target)
        key = f"{id(py)}:{''.join(types)}"  # the function itself, not its name
        if key not in self.helpers:
            sub = _Translator(target, self.ctype, self.helpers, self.law, arg_types=types)
            if sub.fdef.args.defaults or sub.fdef.args.kwonlyargs or sub.fdef.args.vararg \
                    or sub.fdef.args.kwarg:
                raise sub.fail(sub.fdef, "a helper with default, keyword-only or variable "
                                         "arguments")
            if len(sub.args) != len(types):
                raise self.fail(sub.fdef, f"a call of {name!r} with {len(types)} arguments "
                                          f"(it takes {len(sub.args)})")
            cname = f"mcf_{name}" + ("" if all(t == F for t in types) else "_" + "".join(types))
            taken = {v[0] for v in self.helpers.values()}
            base, n = cname, 2
            while cname in taken:
                cname, n = f"{base}_{n}", n + 1
            self.helpers[key] = (cname, "", F)  # a recursive call sees the name
            definition, rtype = sub.function(cname)
            self.helpers[key] = (cname, definition, rtype)
        cname, _, rtype = self.helpers[key]
        return f"{cname}(" + ", ".join(c for c, _ in args) + ")", rtype

    # ---- the law's arrays --------------------------------------------------------------
    def split(self, node: ast.Subscript) -> tuple[str, ast.AST | None]:
        if not isinstance(node.value, ast.Name) or node.value.id not in self.args:
            raise self.fail(node, f"the subscript '{ast.unparse(node)}'")
        arr = node.value.id
        idx = node.slice
        if isinstance(idx, ast.Tuple):
            if len(idx.elts) != 2:
                raise self.fail(node, f"the subscript '{ast.unparse(node)}'")
            row, lane = idx.elts
        else:
            row, lane = None, idx
        if not (isinstance(lane, ast.Name) and lane.id == self.lane):
            raise self.fail(node, f"'{ast.unparse(node)}' (the lane index must be the loop's "
                                  f"{self.lane!r})")
        return arr, row

    def row(self, node: ast.Subscript, row: ast.AST | None, n: int, what: str) -> int:
        v = None if row is None else self.const(row)
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v < n:
            raise self.fail(node, f"'{ast.unparse(node)}' ({what} rows are 0..{n - 1}, "
                                  f"given by constants)")
        return v

    def load(self, node: ast.Subscript) -> tuple[str, str]:
        if self.layout is None:
            raise self.fail(node, f"the subscript '{ast.unparse(node)}' in a helper")
        lay = self.layout
        p, s, sig, _t, y, ref, cmd = self.args
        arr, row = self.split(node)
        if arr == p:
            v = None if row is None else self.const(row)
            if isinstance(v, int) and not isinstance(v, bool):
                return f"prm->{lay.params[self.row(node, row, len(lay.params), 'parameter')]}", F
            if row is None:
                raise self.fail(node, f"'{ast.unparse(node)}'")
            code, t = self.expr(row)
            if t == F:
                raise self.fail(node, f"'{ast.unparse(node)}' (a float index)")
            self.law.dynamic_params = True
            return f"P_[{code}]", F
        if arr == s:
            return f"st->{lay.state[self.row(node, row, len(lay.state), 'state')]}", F
        if arr == y:
            k = self.row(node, row, 3, "measurement")
            return ("gap_m", lay.channel_2, "current_A")[k], F
        if arr == ref and row is None:
            return "reference_m", F
        raise self.fail(node, f"reading '{ast.unparse(node)}'")

    def store(self, node: ast.Subscript, value: str) -> str:
        lay = self.layout
        p, s, sig, _t, y, ref, cmd = self.args
        arr, row = self.split(node)
        if arr == s:
            k = self.row(node, row, len(lay.state), "state")
            self.law.writes_state.add(k)
            return f"st->{lay.state[k]} = {value};"
        if arr == sig:
            k = self.row(node, row, len(lay.signals), "signal")
            self.law.writes_signals.add(k)
            return f"if (sig != NULL) sig->{lay.signals[k]} = {value};"
        if arr == cmd and row is None:
            return f"cmd_ = {value};"
        raise self.fail(node, f"writing '{ast.unparse(node)}' (a law writes s, sig and cmd)")

    # ---- statements --------------------------------------------------------------------
    def block(self, body: list[ast.stmt], depth: int) -> list[str]:
        out: list[str] = []
        pad = "    " * depth
        for node in body:
            if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) \
                    and isinstance(node.value.value, str):
                continue  # a docstring
            if isinstance(node, ast.Pass):
                continue
            if isinstance(node, ast.Assign):
                if len(node.targets) != 1 or isinstance(node.targets[0], ast.Tuple):
                    raise self.fail(node, "multiple or tuple assignment")
                out.append(pad + self.assign(node.targets[0], node.value))
            elif isinstance(node, ast.AugAssign):
                out.append(pad + self.assign(node.target, ast.BinOp(node.target, node.op,
                                                                      node.value)))
            elif isinstance(node, ast.If):
                out += self.if_(node, depth)
            elif isinstance(node, ast.For):
                out += self.for_(node, depth)
            elif isinstance(node, ast.While):
                if node.orelse:
                    raise self.fail(node, "while ... else")
                c, t = self.expr(node.test)
                out.append(f"{pad}while {_paren(self.truth(c, t))} {{")
                out += self.block(node.body, depth + 1)
                out.append(pad + "}")
            elif isinstance(node, ast.Break):
                out.append(pad + "break;")
            elif isinstance(node, ast.Continue):
                out.append(pad + "continue;")
            elif isinstance(node, ast.Return) and self.layout is None:
                if node.value is None:
                    raise self.fail(node, "a helper without a return value")
                c, t = self.expr(node.value)
                self.ret_types.append(t)
                out.append(f"{pad}return {c};")
            else:
                raise self.fail(node, f"the statement '{ast.unparse(node).splitlines()[0]}'")
        return out

    def assign(self, target: ast.AST, value: ast.AST) -> str:
        code, t = self.expr(value)
        if isinstance(target, ast.Name):
            n = target.id
            if n in self.args:
                raise self.fail(target, f"assigning to the argument {n!r}")
            return f"{self.cname(n)} = {self.cast(code, t, self.locals[n])};"
        if isinstance(target, ast.Subscript) and self.layout is not None:
            return self.store(target, self.cast(code, t, F))
        raise self.fail(target, f"assigning to '{ast.unparse(target)}'")

    def if_(self, node: ast.If, depth: int) -> list[str]:
        pad = "    " * depth
        c, t = self.expr(node.test)
        out = [f"{pad}if {_paren(self.truth(c, t))} {{"] + self.block(node.body, depth + 1)
        orelse = node.orelse
        while len(orelse) == 1 and isinstance(orelse[0], ast.If):
            c, t = self.expr(orelse[0].test)
            out.append(f"{pad}}} else if {_paren(self.truth(c, t))} {{")
            out += self.block(orelse[0].body, depth + 1)
            orelse = orelse[0].orelse
        if orelse:
            out.append(pad + "} else {")
            out += self.block(orelse, depth + 1)
        out.append(pad + "}")
        return out

    def for_(self, node: ast.For, depth: int) -> list[str]:
        pad = "    " * depth
        it = node.iter
        if node.orelse or not isinstance(node.target, ast.Name) or not (
                isinstance(it, ast.Call) and isinstance(it.func, ast.Name)
                and it.func.id == "range" and 1 <= len(it.args) <= 2 and not it.keywords):
            raise self.fail(node, "a loop other than 'for k in range(a[, b])'")
        lo, hi = (("0", I), self.expr(it.args[0])) if len(it.args) == 1 else \
            (self.expr(it.args[0]), self.expr(it.args[1]))
        if F in (lo[1], hi[1]):
            raise self.fail(node, "range() of a float")
        if node.target.id in self.args:
            raise self.fail(node, f"a loop over the argument {node.target.id!r}")
        k = self.cname(node.target.id)
        # Python's semantics: the bound is evaluated once, and the name is bound from a
        # hidden counter at each pass (assigning to it in the body does not change the
        # iteration; after the loop it holds the last value)
        self.n_loops += 1
        ctr, bound = f"mc_k{self.n_loops}", f"mc_n{self.n_loops}"
        self.hidden += [ctr, bound]
        out = [f"{pad}{bound} = {hi[0]};",
               f"{pad}for ({ctr} = {lo[0]}; {ctr} < {bound}; ++{ctr}) {{",
               f"{pad}    {k} = {ctr};"]
        out += self.block(node.body, depth + 1)
        out.append(pad + "}")
        return out

    # ---- whole functions ---------------------------------------------------------------
    def declarations(self) -> list[str]:
        return [f"    {self.c_of(t)} {self.cname(n)} = "
                f"{'0.0f' if t == F and self.ctype == 'float' else ('0.0' if t == F else '0')};"
                for n, t in self.locals.items()] + [f"    int64_t {h} = 0;" for h in self.hidden]

    def law_body(self) -> str:
        """The step function's body (the lane loop's body, one lane)."""
        body = self.fdef.body
        if len(self.args) != 7:
            raise self.fail(self.fdef, "a law whose signature is not (p, s, sig, t, y, ref, "
                                       "cmd)")
        stmts = [b for b in body if not (isinstance(b, ast.Expr)
                                         and isinstance(b.value, ast.Constant))]
        loop = stmts[0] if len(stmts) == 1 else None
        cmd = self.args[6]
        if not (isinstance(loop, ast.For) and isinstance(loop.target, ast.Name)
                and ast.unparse(loop.iter) == f"range({cmd}.shape[0])" and not loop.orelse):
            raise self.fail(self.fdef, f"a law that is not one lane loop 'for r in "
                                       f"range({cmd}.shape[0]):' around its whole body")
        self.lane = loop.target.id
        self.infer_locals(loop.body)
        lines = self.block(loop.body, 1)
        head = self.declarations()
        return "\n".join(head + lines)

    def function(self, cname: str) -> tuple[str, str]:
        self.infer_locals(self.fdef.body)
        for a in self.args:
            self.locals.pop(a, None)
        lines = self.block(self.fdef.body, 1)
        if not self.ret_types:
            raise self.fail(self.fdef, "a helper that returns nothing")
        rtype = self.ret_types[0]
        for t in self.ret_types[1:]:
            rtype = _unify(rtype, t)
        if rtype != self.ret_types[0] or any(t != rtype for t in self.ret_types):
            rtype = F if F in self.ret_types else rtype
        params = ", ".join(f"{self.c_of(t)} {self.cname(a)}"
                           for a, t in zip(self.args, self.arg_types, strict=True))
        text = "\n".join([f"static {self.c_of(rtype)} {cname}({params})", "{"]
                         + self.declarations() + lines + ["}"])
        return text, rtype


def _paren(code: str) -> str:
    """``code`` in one pair of parentheses (not two)."""
    if code.startswith("(") and code.endswith(")"):
        depth = 0
        for k, ch in enumerate(code):
            depth += (ch == "(") - (ch == ")")
            if depth == 0 and k < len(code) - 1:
                break
        else:
            return code
    return f"({code})"


class _Unknown(Exception):
    """A name whose type is not known yet (type inference iterates)."""


def translate_law(kernel: Any, layout: LawLayout, ctype: str = "double") -> TranslatedLaw:
    """Translate ``kernel`` (a numba law or its Python function) with ``layout``'s C names
    to a :class:`TranslatedLaw` in ``ctype`` (``"double"`` or ``"float"``).

    Parameters
    ----------
    kernel : callable
        The compiled law (numba ``njit`` function) or its Python function; its source
        file must be available.
    layout : LawLayout
        The C names of its rows.
    ctype : {"double", "float"}
        The C arithmetic type (default ``"double"``).

    Returns
    -------
    TranslatedLaw
        The step function's body and the static helpers it calls.

    Raises
    ------
    ExportError
        For an unknown ``ctype``, a missing source, or a construct outside the
        translatable subset (named with its line).
    """
    if ctype not in ("double", "float"):
        raise ExportError(f"ctype must be 'double' or 'float', got {ctype!r}")
    law = TranslatedLaw(body="", helpers=[])
    helpers: dict[str, tuple[str, str, str]] = {}
    tr = _Translator(kernel, ctype, helpers, law, layout=layout)
    law.body = tr.law_body()
    law.helpers = [d for _, d, _ in helpers.values()]
    return law
