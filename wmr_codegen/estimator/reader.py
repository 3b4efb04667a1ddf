"""Read a generated CasADi builder module without executing its text.

The modules that `wmr-codegen generate` writes (derive/emit.py) have a few fixed
shapes: a docstring, `import casadi as ca`, a `PARAMS = {...}` literal, and one
`def build()` whose body is assignments of names (constants, `ca.SX.sym(...)` inputs
read by index, arithmetic and `ca.*` calls on names) and `functions[...] =
ca.Function(...)`. This reader walks the syntax tree and evaluates exactly those
shapes with CasADi; any other node (an import, an attribute outside the list, a
call of anything that is not `ca.<allowed>`, a loop, a lambda, ...) is refused with
the file and line. No SymPy, no exec, no eval.
"""
from __future__ import annotations

import ast
import operator
from collections.abc import Callable
from typing import Any

import casadi as ca

from wmr_codegen.errors import InputError

# The casadi names the emitters use; nothing else is reachable from the text.
CA_CALLS: dict[str, Callable[..., Any]] = {
    "SX": ca.SX, "vertcat": ca.vertcat, "reshape": ca.reshape, "Function": ca.Function,
    "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "sqrt": ca.sqrt, "exp": ca.exp, "log": ca.log,
    "ceil": ca.ceil, "floor": ca.floor, "fabs": ca.fabs, "atan2": ca.atan2, "fmin": ca.fmin, "fmax": ca.fmax,
}
CA_CONSTANTS = {"pi": ca.pi}
_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv, ast.Pow: operator.pow}
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos}


class _Reader:
    def __init__(self, origin: str) -> None:
        self.origin = origin
        self.env: dict[str, Any] = {}
        self.functions: dict[str, ca.Function] = {}

    def fail(self, node: ast.AST, what: str) -> InputError:
        line = getattr(node, "lineno", "?")
        return InputError(self.origin, None, f"line {line}: {what}: not a module written by 'wmr-codegen generate'")

    # -- expressions -------------------------------------------------------------
    def expr(self, node: ast.expr) -> Any:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str)) and not isinstance(node.value, bool):
            return node.value
        if isinstance(node, ast.Name):
            if node.id not in self.env:
                raise self.fail(node, f"name {node.id!r} used before it is assigned")
            return self.env[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            left, right = self.expr(node.left), self.expr(node.right)
            if isinstance(node.op, ast.Pow) and type(right) is int and abs(right) > 64:
                raise self.fail(node, "an integer power above 64")  # the emitters write squares and cubes
            return _BINARY[type(node.op)](left, right)
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            return _UNARY[type(node.op)](self.expr(node.operand))
        if isinstance(node, ast.List):
            return [self.expr(e) for e in node.elts]
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        if isinstance(node, ast.Attribute):
            return self.attribute(node)
        if isinstance(node, ast.Call):
            return self.call(node)
        raise self.fail(node, f"{type(node).__name__} is not one of the emitted shapes")

    def subscript(self, node: ast.Subscript) -> Any:
        """`name[i]` or `name[i, j]` with integer constants (inputs read by index)."""
        base = self.expr(node.value)
        idx = node.slice
        parts = idx.elts if isinstance(idx, ast.Tuple) else [idx]
        if not all(isinstance(p, ast.Constant) and type(p.value) is int for p in parts) or not isinstance(base, ca.SX):
            raise self.fail(node, "only a CasADi symbol indexed by integer constants")
        index = tuple(p.value for p in parts)
        if any(not 0 <= i < n for i, n in zip(index, base.shape)) or len(index) > 2:
            raise self.fail(node, f"index {index} out of the shape {base.shape}")
        return base[index if len(index) == 2 else index[0]]

    def attribute(self, node: ast.Attribute) -> Any:
        """`ca.pi` and `<expression>.T`; `ca.<call>` only as the callee of a call."""
        if isinstance(node.value, ast.Name) and node.value.id == "ca" and node.attr in CA_CONSTANTS:
            return CA_CONSTANTS[node.attr]
        if node.attr == "T":
            value = self.expr(node.value)
            if isinstance(value, ca.SX):
                return value.T
        raise self.fail(node, f"attribute {ast.unparse(node)!r}")

    def call(self, node: ast.Call) -> Any:
        if node.keywords:
            raise self.fail(node, "keyword arguments")
        f = node.func
        args = [self.expr(a) for a in node.args]
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "ca" and f.attr in CA_CALLS:
            if f.attr == "Function":
                return self.function(node, args)
            return CA_CALLS[f.attr](*args)
        if ast.unparse(f) == "ca.SX.sym" and len(args) in (2, 3) and isinstance(args[0], str) and all(type(a) is int for a in args[1:]):
            return ca.SX.sym(*args)
        raise self.fail(node, f"call of {ast.unparse(f)!r}")

    def function(self, node: ast.Call, args: list[Any]) -> ca.Function:
        if len(args) != 5 or not isinstance(args[0], str) or not all(isinstance(a, list) for a in args[1:]):
            raise self.fail(node, "ca.Function(name, [inputs], [outputs], [input names], [output names])")
        return ca.Function(*args)

    # -- statements --------------------------------------------------------------
    def module(self, tree: ast.Module) -> tuple[dict[str, float], ast.FunctionDef]:
        params, build = None, None
        for i, node in enumerate(tree.body):
            if i == 0 and _is_docstring(node):
                continue
            if isinstance(node, ast.Import) and [(a.name, a.asname) for a in node.names] == [("casadi", "ca")]:
                continue
            if _assigns(node, "PARAMS"):
                params = ast.literal_eval(node.value)
                if not isinstance(params, dict) or not all(isinstance(k, str) and type(v) is float for k, v in params.items()):
                    raise self.fail(node, "PARAMS must be a dict of names to floats")
                continue
            if isinstance(node, ast.FunctionDef) and node.name == "build" and build is None and not _has_args(node):
                build = node
                continue
            raise self.fail(node, f"top-level {type(node).__name__}")
        if params is None or build is None:
            raise InputError(self.origin, None, "no PARAMS or no build(): not a module written by 'wmr-codegen generate'")
        return params, build

    def build(self, fn: ast.FunctionDef) -> None:
        body = fn.body[1:] if fn.body and _is_docstring(fn.body[0]) else fn.body
        for stmt in body:
            if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1:
                target = stmt.targets[0]
                if isinstance(target, ast.Name) and target.id not in ("ca", "functions"):
                    self.env[target.id] = self.expr(stmt.value)
                    continue
                if (
                    isinstance(target, ast.Subscript) and isinstance(target.value, ast.Name)
                    and target.value.id == "functions" and isinstance(target.slice, ast.Constant)
                    and isinstance(target.slice.value, str) and "functions" in self.env
                ):
                    value = self.expr(stmt.value)
                    if not isinstance(value, ca.Function):
                        raise self.fail(stmt, "functions[...] must be a ca.Function")
                    self.functions[target.slice.value] = value
                    continue
            if (
                isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name) and stmt.target.id == "functions"
                and isinstance(stmt.value, ast.Dict) and not stmt.value.keys
            ):
                self.env["functions"] = {}
                continue
            if isinstance(stmt, ast.Return) and isinstance(stmt.value, ast.Name) and stmt.value.id == "functions" and stmt is body[-1]:
                return
            raise self.fail(stmt, f"{type(stmt).__name__} in build()")
        raise self.fail(fn, "build() does not end with 'return functions'")


def _is_docstring(node: ast.stmt) -> bool:
    return isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)


def _assigns(node: ast.stmt, name: str) -> bool:
    return isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name) and node.targets[0].id == name


def _has_args(fn: ast.FunctionDef) -> bool:
    a = fn.args
    return bool(a.posonlyargs or a.args or a.vararg or a.kwonlyargs or a.kwarg or fn.decorator_list)


def read_builder(source: str, origin: str) -> tuple[dict[str, ca.Function], dict[str, float]]:
    """The functions and PARAMS of a generated builder module's text."""
    try:
        tree = ast.parse(source, filename=origin)
    except SyntaxError as exc:
        raise InputError(origin, None, f"line {exc.lineno}: not Python ({exc.msg})") from None
    reader = _Reader(origin)
    params, build = reader.module(tree)
    reader.build(build)
    if not reader.functions:
        raise InputError(origin, None, "build() creates no casadi.Function")
    return reader.functions, params
