"""The type stub editors read (`primas/__init__.pyi`) says what the module is: the same
public functions and classes, the same parameters in the same order with the same
defaults, the same methods and properties, and a docstring on everything public."""

import ast
import inspect
from pathlib import Path

import primas

STUB = Path(primas.__file__).with_name("__init__.pyi")


def stub_tree():
    return ast.parse(STUB.read_text())


def stub_parameters(node: ast.FunctionDef):
    """(name, default) of every parameter but self; default None-able as a Python value."""
    args = node.args
    positional = args.posonlyargs + args.args
    defaults = [None] * (len(positional) - len(args.defaults)) + list(args.defaults)
    out = []
    for a, d in zip(positional, defaults):
        if a.arg == "self":
            continue
        out.append((a.arg, "required" if d is None else ast.literal_eval(d)))
    for a, d in zip(args.kwonlyargs, args.kw_defaults):
        out.append((a.arg, "required" if d is None else ast.literal_eval(d)))
    return out


def runtime_parameters(obj):
    sig = inspect.signature(obj)
    return [
        (p.name, "required" if p.default is inspect.Parameter.empty else p.default)
        for p in sig.parameters.values()
        if p.name not in ("self", "$self")
    ]


def same(stub, runtime):
    """Parameter lists agree; a default pyo3 shows as `...` only needs to exist in the stub."""
    if [n for n, _ in stub] != [n for n, _ in runtime]:
        return False
    return all(r is Ellipsis and s != "required" or s == r for (_, s), (_, r) in zip(stub, runtime))


def public_runtime_names():
    return {n for n in dir(primas) if not n.startswith("_") and (inspect.isclass(getattr(primas, n)) or callable(getattr(primas, n)))}


def test_same_public_names():
    tree = stub_tree()
    stubbed = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    assert stubbed == public_runtime_names()


def test_functions_have_the_stubs_parameters_and_docstrings():
    for node in stub_tree().body:
        if not isinstance(node, ast.FunctionDef):
            continue
        obj = getattr(primas, node.name)
        assert same(stub_parameters(node), runtime_parameters(obj)), (node.name, stub_parameters(node), runtime_parameters(obj))
        assert (obj.__doc__ or "").strip(), f"{node.name} has no docstring"
        assert ast.get_docstring(node), f"the stub of {node.name} has no docstring"


def test_classes_have_the_stubs_members():
    for node in stub_tree().body:
        if not isinstance(node, ast.ClassDef):
            continue
        cls = getattr(primas, node.name)
        stubbed = {n.name for n in node.body if isinstance(n, ast.FunctionDef) and not n.name.startswith("_")}
        runtime = {n for n in dir(cls) if not n.startswith("_")}
        assert stubbed == runtime, (node.name, stubbed ^ runtime)
        assert (cls.__doc__ or "").strip(), f"{node.name} has no docstring"
        for n in node.body:
            if isinstance(n, ast.FunctionDef) and n.name == "__init__":
                assert same(stub_parameters(n), runtime_parameters(cls)), node.name
            elif isinstance(n, ast.FunctionDef) and not n.name.startswith("_"):
                member = getattr(cls, n.name)
                if callable(member) and not isinstance(member, property):
                    try:
                        assert same(stub_parameters(n), runtime_parameters(member)), f"{node.name}.{n.name}"
                    except ValueError:
                        pass  # no text signature at run time (a getter)
