"""The type stubs describe what the module has: the same names, and the same parameters."""

import ast
import inspect
import pathlib

import nullspace as ns

STUBS = pathlib.Path(ns.__file__).with_name("__init__.pyi")


def stub_signatures():
    tree = ast.parse(STUBS.read_text())
    out = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            out[node.name] = [a.arg for a in node.args.args]
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, ast.FunctionDef):
                    out[f"{node.name}.{item.name}"] = [a.arg for a in item.args.args]
    return out


def test_stubs_ship_with_the_package():
    assert STUBS.is_file()
    assert STUBS.with_name("py.typed").is_file()


def test_every_function_has_its_stub_with_the_same_parameters():
    stubs = stub_signatures()
    for name in ns.__all__:
        obj = getattr(ns, name)
        if callable(obj) and not isinstance(obj, type):
            params = list(inspect.signature(obj).parameters)
            assert stubs.get(name) == params, name
    for cls in (ns.ConstraintModel, ns.Policy):
        for name, member in vars(cls).items():
            if name.startswith("_") or isinstance(member, property) or not callable(member):
                continue
            bound = getattr(cls, name)
            params = list(inspect.signature(bound).parameters)
            stub = stubs.get(f"{cls.__name__}.{name}")
            assert stub is not None, f"{cls.__name__}.{name} has no stub"
            # The stub's first parameter is self or cls; a classmethod's signature omits cls.
            assert stub[1:] == [p for p in params if p not in ("self", "cls")], name
