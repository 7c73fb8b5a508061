"""The type stubs (p3d_tools/__init__.pyi) describe what the module has:
every export, and each native function's parameters by name and kind."""
import ast
import inspect
from pathlib import Path

import p3d_tools
from p3d_tools import _native

STUB = Path(p3d_tools.__file__).with_name("__init__.pyi")


def stub_defs():
    defs = {}
    for node in ast.parse(STUB.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            defs[node.name] = node
        elif isinstance(node, ast.AnnAssign):
            defs[node.target.id] = node
    return defs


def stub_params(fn):
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    if a.vararg:
        names.append("*" + a.vararg.arg)
    if a.kwarg:
        names.append("**" + a.kwarg.arg)
    return [n for n in names if n != "self"]


def runtime_params(obj):
    out = []
    for p in inspect.signature(obj).parameters.values():
        prefix = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "")
        out.append(prefix + p.name)
    return out


def test_every_export_has_a_stub():
    defs = stub_defs()
    missing = [name for name in p3d_tools.__all__ if name not in defs]
    assert not missing, f"not in {STUB.name}: {missing}"


def test_native_signatures_match_the_stubs():
    defs = stub_defs()
    checked = 0
    for name in p3d_tools.__all__:
        obj = getattr(_native, name, None)
        if obj is None or not callable(obj) or name not in defs:
            continue
        node = defs[name]
        if isinstance(node, ast.ClassDef):
            init = next(n for n in node.body if isinstance(n, ast.FunctionDef) and n.name == "__init__")
            assert stub_params(init) == runtime_params(obj), name
            for method in (n for n in node.body if isinstance(n, ast.FunctionDef) and not n.name.startswith("_")):
                if isinstance(getattr(obj, method.name, None), property) or method.decorator_list:
                    continue
                assert stub_params(method) == runtime_params(getattr(obj, method.name))[1:] \
                    or stub_params(method) == runtime_params(getattr(obj, method.name)), f"{name}.{method.name}"
        else:
            assert stub_params(node) == runtime_params(obj), name
        checked += 1
    assert checked >= 12


def test_every_public_function_has_an_example():
    for name in p3d_tools.__all__:
        obj = getattr(p3d_tools, name)
        if callable(obj) and not isinstance(obj, type) or name in ("Evaluator", "P3Depth"):
            assert "Example" in (obj.__doc__ or ""), f"{name} has no example in its docstring"
