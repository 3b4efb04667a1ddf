"""Reading a generated model_functions.py as data: nothing in the file is ever run.

`wmr-codegen generate` writes model_functions.py (derive/emit.py) for people to
read, and a model directory travels like a data file: a sweep spec names one,
and every Dask worker loads it. So the text is parsed with `ast` and accepted
only in the shape emit.py writes:

    '''docstring'''
    import casadi as ca
    PARAMS = {'m_c': 30.0, ...}                   # the Table 1 keys, each a number
    def build() -> dict[str, ca.Function]:
        '''docstring'''
        m_c = 30.0                                 # each parameter once, as in PARAMS
        functions: dict[str, ca.Function] = {}
        NAME = ca.SX.sym('v', 2)                   # an input
        NAME = NAME[0]                             # one of its entries
        NAME = EXPR                                # numbers, names, + - * / **, unary -,
                                                   # and the calls of ELEMENTWISE
        NAME = ca.reshape(ca.SX(ca.vertcat(EXPR, ...)), COLS, ROWS).T
        functions['M'] = ca.Function('M', [NAME, ...], [NAME], ['v', ...], ['M'])
        return functions

The accepted tree becomes a short list of steps, which `ModelProgram.build`
evaluates over a fixed table of CasADi calls: never exec, eval or compile.
Anything else is refused with one line naming the file, the line and the
construct (docs/DECISIONS.md, section 3).
"""
from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NoReturn

import casadi as ca

from wmr_codegen.errors import InputError
from wmr_codegen.params import PARAMETER_KEYS

# The generated module is about 7 kB; a model with a thousand times more terms still fits.
MAX_SOURCE_BYTES = 8 << 20
# Expression nesting: the generated module nests 24 levels deep (cse keeps expressions short).
MAX_DEPTH = 200
# The largest input is the state x (5 entries).
MAX_INPUT_SIZE = 64
# Integer literals are exponents and the terms of rationals such as (1/4); 2**53 keeps them exact
# as doubles, and the bit bound stops 9**9**9 from taking the machine's memory.
MAX_INT = 2**53
MAX_INT_BITS = 1024
# What derive/emit.py's printer writes for the functions of the derivation (math.sin -> ca.sin).
# tests/test_model_reader.py checks that generated/ uses exactly these.
ELEMENTWISE: dict[str, Callable[[Any], Any]] = {"sin": ca.sin, "cos": ca.cos}
_BINARY: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv, ast.Pow: operator.pow,
}
_ANNOTATION = ast.dump(ast.parse("dict[str, ca.Function]", mode="eval").body)
_NO_ARGUMENTS = ast.dump(ast.arguments(posonlyargs=[], args=[], vararg=None, kwonlyargs=[], kw_defaults=[], kwarg=None, defaults=[]))
_RESERVED = {"ca", "functions", "PARAMS"}

# An expression step: ("num", value) | ("name", id) | ("neg", e) | ("call", f, e) | ("bin", op, e, e).
Expr = tuple


@dataclass(frozen=True)
class ModelProgram:
    """A generated model module as checked data: PARAMS and the steps of build()."""

    origin: str
    params: dict[str, float]
    constants: dict[str, float]  # the parameter assignments of build(), equal to PARAMS
    steps: tuple[tuple, ...]  # (line, kind, ...) in source order

    def build(self, params: ca.SX | None = None) -> dict[str, ca.Function]:
        """The CasADi functions of build(). With `params` (an SX column of len(self.params)
        entries, in the order of PARAMS), each parameter is its entry instead of its number
        and every function takes `params` as its first input."""
        keys = list(self.params)
        env: dict[str, Any] = {k: (self.constants[k] if params is None else params[keys.index(k)]) for k in keys}
        functions: dict[str, ca.Function] = {}
        for step in self.steps:
            line, kind = step[0], step[1]
            try:
                if kind == "sym":
                    env[step[2]] = ca.SX.sym(step[3], step[4])
                elif kind == "item":
                    env[step[2]] = env[step[3]][step[4]]
                elif kind == "expr":
                    env[step[2]] = _evaluate(step[3], env)
                elif kind == "matrix":
                    _, _, target, entries, cols, rows = step
                    env[target] = ca.reshape(ca.SX(ca.vertcat(*(_evaluate(e, env) for e in entries))), cols, rows).T
                else:  # function
                    _, _, name, ins, outs, in_names, out_names = step
                    args = [env[n] for n in ins]
                    if params is None:
                        functions[name] = ca.Function(name, args, [env[n] for n in outs], in_names, out_names)
                    else:
                        functions[name] = ca.Function(name, [params, *args], [env[n] for n in outs], ["params", *in_names], out_names)
            except (ArithmeticError, RuntimeError, TypeError, ValueError) as exc:
                raise InputError(self.origin, None, f"line {line}: cannot be evaluated ({type(exc).__name__}: {exc})") from None
        return functions


def _evaluate(e: Expr, env: dict[str, Any]) -> Any:
    tag = e[0]
    if tag == "num":
        return e[1]
    if tag == "name":
        return env[e[1]]
    if tag == "neg":
        return operator.neg(_evaluate(e[1], env))
    if tag == "call":
        return e[1](_evaluate(e[2], env))
    a, b = _evaluate(e[2], env), _evaluate(e[3], env)
    if e[1] is operator.pow and type(a) is int and type(b) is int and (abs(b) > 64 or abs(a) > MAX_INT):
        raise ArithmeticError(f"integer power {a} ** {b} is too large")
    out = e[1](a, b)
    if type(out) is int and out.bit_length() > MAX_INT_BITS:
        raise ArithmeticError(f"an integer of {out.bit_length()} bits")
    if isinstance(out, complex):
        raise ArithmeticError(f"a complex number ({out})")
    return out


def read_model(source: str, origin: str) -> ModelProgram:
    """Check the text of a generated model_functions.py and return it as a ModelProgram.

    Raises InputError naming `origin`, the line and the construct for anything
    derive/emit.py does not write. Nothing of the text is executed.
    """
    if len(source) > MAX_SOURCE_BYTES:
        raise InputError(origin, None, f"larger than the limit of {MAX_SOURCE_BYTES} characters for a generated model")
    try:
        tree = ast.parse(source, filename=origin)
    except SyntaxError as exc:
        raise InputError(origin, None, f"line {exc.lineno}: not valid Python ({exc.msg})") from None
    except (ValueError, RecursionError, MemoryError) as exc:  # a NUL byte, or absurd nesting
        raise InputError(origin, None, f"cannot be parsed ({type(exc).__name__}: {exc})") from None
    try:
        return _Reader(source, origin).module(tree)
    except RecursionError:  # the checks bound every depth they recurse on; this is a second guard
        raise InputError(origin, None, "nested too deeply for a generated model") from None


class _Reader:
    """The check: each statement must have one of the shapes of the module docstring."""

    def __init__(self, source: str, origin: str) -> None:
        self.source, self.origin = source, origin
        self.kinds: dict[str, str] = {}  # name -> number | sx | input | matrix
        self.sizes: dict[str, int] = {}  # input name -> entries

    def refuse(self, node: ast.AST, expected: str | None = None) -> NoReturn:
        text = ast.get_source_segment(self.source, node) or type(node).__name__
        text = text if len(text) <= 80 else text[:77] + "..."
        wanted = f" (expected {expected})" if expected else ""
        raise InputError(
            self.origin, None,
            f"line {getattr(node, 'lineno', 1)}: {type(node).__name__} `{text}` is not what 'wmr-codegen generate' "
            f"writes{wanted}; refused, nothing in the file was run",
        )

    def module(self, tree: ast.Module) -> ModelProgram:
        body = tree.body
        if len(body) < 4:
            self.refuse(body[-1] if body else tree, "a docstring, import casadi as ca, PARAMS and def build(), in this order")
        doc, imp, params_node, build = body[:4]
        self.docstring(doc)
        if not (isinstance(imp, ast.Import) and [(a.name, a.asname) for a in imp.names] == [("casadi", "ca")]):
            self.refuse(imp, "`import casadi as ca`")
        params = self.params(params_node)
        if not (
            isinstance(build, ast.FunctionDef) and build.name == "build" and not build.decorator_list
            and _matches(build.args, _NO_ARGUMENTS) and build.returns is not None
            and _matches(build.returns, _ANNOTATION) and not getattr(build, "type_params", None)
        ):
            self.refuse(build, "`def build() -> dict[str, ca.Function]:`")
        if len(body) > 4:
            self.refuse(body[4], "nothing after build()")
        return self.build(build, params)

    def docstring(self, node: ast.stmt) -> None:
        if not (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)):
            self.refuse(node, "a docstring")

    def number(self, node: ast.expr) -> float | int:
        """A numeric literal, with an optional unary minus (a negative `a`)."""
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub) and isinstance(node.operand, ast.Constant):
            return operator.neg(self.number(node.operand))
        if not (isinstance(node, ast.Constant) and type(node.value) in (int, float)):
            self.refuse(node, "a number")
        value = node.value
        if type(value) is int and abs(value) > MAX_INT or type(value) is float and not math.isfinite(value):
            self.refuse(node, "a finite number, an integer of at most 2**53")
        return value

    def params(self, node: ast.stmt) -> dict[str, float]:
        if not (
            isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
            and node.targets[0].id == "PARAMS" and isinstance(node.value, ast.Dict)
        ):
            self.refuse(node, "`PARAMS = {...}`")
        out: dict[str, float] = {}
        for key, value in zip(node.value.keys, node.value.values):
            if not (isinstance(key, ast.Constant) and key.value in PARAMETER_KEYS and key.value not in out):
                self.refuse(key or node, f"one of the parameters {', '.join(PARAMETER_KEYS)}, each once")
            out[key.value] = float(self.number(value))
        if len(out) != len(PARAMETER_KEYS):
            self.refuse(node, f"every parameter of {', '.join(PARAMETER_KEYS)}")
        return out

    def build(self, fn: ast.FunctionDef, params: dict[str, float]) -> ModelProgram:
        body = fn.body
        if len(body) < len(params) + 4:
            self.refuse(fn, "a docstring, the parameters, functions = {}, the functions and return functions")
        self.docstring(body[0])
        constants: dict[str, float] = {}
        for node in body[1 : 1 + len(params)]:
            if not (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)):
                self.refuse(node, "the assignment of a parameter")
            name, value = node.targets[0].id, self.number(node.value)
            if name not in params or name in constants or not _same(value, params[name]):
                self.refuse(node, "the assignment of a parameter of PARAMS, once, to its value in PARAMS")
            constants[name] = value
            self.kinds[name] = "number"
        head = body[1 + len(params)]
        if not (
            isinstance(head, ast.AnnAssign) and isinstance(head.target, ast.Name) and head.target.id == "functions"
            and _matches(head.annotation, _ANNOTATION) and isinstance(head.value, ast.Dict) and not head.value.keys
            and head.simple == 1
        ):
            self.refuse(head, "`functions: dict[str, ca.Function] = {}`")
        last = body[-1]
        if not (isinstance(last, ast.Return) and isinstance(last.value, ast.Name) and last.value.id == "functions"):
            self.refuse(last, "`return functions` at the end")
        steps: list[tuple] = []
        defined: set[str] = set()
        for node in body[2 + len(params) : -1]:
            steps.append(self.statement(node, defined))
        if not defined:
            self.refuse(fn, "at least one ca.Function")
        return ModelProgram(self.origin, params, constants, tuple(steps))

    def statement(self, node: ast.stmt, defined: set[str]) -> tuple:
        if not (isinstance(node, ast.Assign) and len(node.targets) == 1):
            self.refuse(node)
        target, value, line = node.targets[0], node.value, node.lineno
        if isinstance(target, ast.Subscript):
            return self.function(node, target, value, defined)
        if not isinstance(target, ast.Name) or target.id in _RESERVED:
            self.refuse(target, "a name to assign")
        name = target.id
        if _is_call(value, "SX", "sym"):
            if not (len(value.args) == 2 and _const(value.args[0], str) and _const(value.args[1], int)
                    and 1 <= value.args[1].value <= MAX_INPUT_SIZE):
                self.refuse(value, f"ca.SX.sym('name', size) with 1 <= size <= {MAX_INPUT_SIZE}")
            self.kinds[name], self.sizes[name] = "input", value.args[1].value
            return (line, "sym", name, value.args[0].value, value.args[1].value)
        if isinstance(value, ast.Subscript):
            src = value.value
            if not (isinstance(src, ast.Name) and self.kinds.get(src.id) == "input" and _const(value.slice, int)
                    and 0 <= value.slice.value < self.sizes[src.id]):
                self.refuse(value, "an entry of an input")
            self.kinds[name] = "sx"
            return (line, "item", name, src.id, value.slice.value)
        if isinstance(value, ast.Attribute) and value.attr == "T" and _is_call(value.value, "reshape"):
            return self.matrix(node, name, value.value)
        expr = self.expr(value, 0)
        self.kinds[name] = "sx"
        return (line, "expr", name, expr)

    def matrix(self, node: ast.stmt, name: str, call: ast.Call) -> tuple:
        inner = call.args[0] if len(call.args) == 3 else None
        ok = (
            inner is not None and _is_call(inner, "SX") and len(inner.args) == 1 and _is_call(inner.args[0], "vertcat")
            and _const(call.args[1], int) and _const(call.args[2], int)
        )
        if not ok:
            self.refuse(node, "ca.reshape(ca.SX(ca.vertcat(...)), cols, rows).T")
        entries = inner.args[0].args
        cols, rows = call.args[1].value, call.args[2].value
        if not (entries and cols >= 1 and rows >= 1 and cols * rows == len(entries)):
            self.refuse(node, "cols x rows entries")
        self.kinds[name] = "matrix"
        return (node.lineno, "matrix", name, tuple(self.expr(e, 0) for e in entries), cols, rows)

    def function(self, node: ast.stmt, target: ast.Subscript, value: ast.expr, defined: set[str]) -> tuple:
        if not (isinstance(target.value, ast.Name) and target.value.id == "functions" and _const(target.slice, str)):
            self.refuse(target, "functions['name']")
        key = target.slice.value
        args = value.args if _is_call(value, "Function") else []
        shapes = len(args) == 5 and _const(args[0], str) and args[0].value == key and all(isinstance(a, ast.List) for a in args[1:])
        if not shapes or key in defined:
            self.refuse(value, f"ca.Function({key!r}, [inputs], [output], [names], [names]), once")
        ins, outs, in_names, out_names = (a.elts for a in args[1:])
        if not all(isinstance(n, ast.Name) and self.kinds.get(n.id) == "input" for n in ins):
            self.refuse(args[1], "a list of inputs made by ca.SX.sym")
        if not (len(outs) == 1 and isinstance(outs[0], ast.Name) and self.kinds.get(outs[0].id) == "matrix"):
            self.refuse(args[2], "one output made by ca.reshape")
        for names, count in ((in_names, len(ins)), (out_names, 1)):
            if len(names) != count or not all(_const(n, str) for n in names):
                self.refuse(value, "a string naming each input and output")
        defined.add(key)
        return (node.lineno, "function", key, tuple(n.id for n in ins), (outs[0].id,),
                [n.value for n in in_names], [n.value for n in out_names])

    def expr(self, node: ast.expr, depth: int) -> Expr:
        if depth > MAX_DEPTH:
            self.refuse(node, f"at most {MAX_DEPTH} levels of nesting")
        if isinstance(node, ast.Constant):
            return ("num", self.number(node))
        if isinstance(node, ast.Name):
            if self.kinds.get(node.id) not in ("number", "sx"):
                self.refuse(node, "a parameter or a value assigned before")
            return ("name", node.id)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            return ("bin", _BINARY[type(node.op)], self.expr(node.left, depth + 1), self.expr(node.right, depth + 1))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return ("neg", self.expr(node.operand, depth + 1))
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in ELEMENTWISE
                and isinstance(node.func.value, ast.Name) and node.func.value.id == "ca" and len(node.args) == 1
                and not node.keywords):
            return ("call", ELEMENTWISE[node.func.attr], self.expr(node.args[0], depth + 1))
        self.refuse(node)


def _matches(node: ast.AST, dump: str) -> bool:
    """node is the tree of `dump`; counted first, because ast.dump recurses (a default
    argument of 5000 nested minus signs would exhaust Python's stack)."""
    return sum(1 for _ in ast.walk(node)) <= 16 and ast.dump(node) == dump


def _same(a: float, b: float) -> bool:
    """Equal as doubles, the sign of zero included."""
    return float(a) == float(b) and math.copysign(1.0, a) == math.copysign(1.0, b)


def _const(node: ast.AST, kind: type) -> bool:
    return isinstance(node, ast.Constant) and type(node.value) is kind


def _is_call(node: ast.AST, *attrs: str) -> bool:
    """node is a call, without keywords, of ca.<attrs[0]>.<attrs[1]>..."""
    if not (isinstance(node, ast.Call) and not node.keywords):
        return False
    f: ast.AST = node.func
    for attr in reversed(attrs):
        if not (isinstance(f, ast.Attribute) and f.attr == attr):
            return False
        f = f.value
    return isinstance(f, ast.Name) and f.id == "ca"
