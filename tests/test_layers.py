"""The layers of docs/architecture.md hold in the code: imports only point down.

The list of layers is read from the document itself, so the document and the code
cannot drift apart: every module is named in a layer (the first that names it; a
later mention refers back, and a folder stands for its modules), every import (at
module level or inside a function) goes to the module's own layer or one listed
before it, and no modules import each other in a cycle.
"""

import ast
import re
from pathlib import Path

from tuner import _HOMES

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = {"tuner": ROOT / "tuner", "tuner.models": ROOT / "models",
            "tuner.studies": ROOT / "studies"}


def _modules():
    """Every module of the installed package: dotted name -> file."""
    out = {}
    for package, folder in PACKAGES.items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder).with_suffix("").parts
            if any(p == "__pycache__" for p in rel):
                continue
            name = ".".join((package,) + (rel[:-1] if rel[-1] == "__init__" else rel))
            out[name] = path
    return out


def _layers():
    """The numbered list of the Layers section: module name -> layer number."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    items = re.split(r"\n(?=\d+\. )", "\n" + section)
    modules = _modules()
    where = {}
    for item in items:
        head = re.match(r"(\d+)\. ", item)
        if not head:
            continue
        layer = int(head.group(1))
        for path in re.findall(r"`((?:tuner|models|studies)/[\w/.]*)`", item):
            named = _named(path, modules)
            assert named, f"docs/architecture.md names {path}, which is not a module"
            for m in named:
                # a module's layer is the first that names it; later mentions refer back
                where.setdefault(m, layer)
    return where


def _named(path, modules):
    """The modules a path of the document stands for."""
    dotted = {"models": "tuner.models", "studies": "tuner.studies"}
    head, _, rest = path.partition("/")
    base = dotted.get(head, "tuner")
    rest = rest.rstrip("/")
    if rest.endswith(".py"):
        rest = rest[:-3]
    name = base + ("." + rest.replace("/", ".") if rest else "")
    if name.endswith(".__init__"):
        return [name[:-len(".__init__")]]
    if path.endswith("/"):
        return [m for m in modules if m == name or m.startswith(name + ".")]
    return [name] if name in modules else []


def _resolve(module, level, base, modules):
    """The module an ``import``/``from`` statement refers to (relative ones too)."""
    if level:
        parts = module.split(".")
        parent = parts if modules[module].name == "__init__.py" else parts[:-1]
        parent = parent[:len(parent) - (level - 1)]
        base = ".".join(parent + ([base] if base else []))
    return base


def _main_block(node):
    test = node.test
    return (isinstance(test, ast.Compare) and isinstance(test.left, ast.Name)
            and test.left.id == "__name__")


def _imports(module, path, modules):
    """``(target module, line, at module level)`` of every tuner import in ``path``."""
    tree = ast.parse(path.read_text())
    found = []

    def visit(node, top):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _main_block(child):
                continue  # a command line: it may import the CLI
            inner = top and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                   ast.ClassDef))
            if isinstance(child, ast.ImportFrom):
                base = _resolve(module, child.level, child.module, modules)
                for alias in child.names:
                    full = f"{base}.{alias.name}"
                    target = full if full in modules else base
                    if target == "tuner":  # the lazy names of the package: their homes
                        target = _HOMES.get(alias.name, target)
                    if target in modules:
                        found.append((target, child.lineno, top))
            elif isinstance(child, ast.Import):
                for alias in child.names:
                    if alias.name in modules:
                        found.append((alias.name, child.lineno, top))
            # type-checking-only blocks and try/except around imports stay module level
            visit(child, inner if not isinstance(child, (ast.If, ast.Try, ast.With)) else top)

    visit(tree, True)
    return found


def _graph():
    modules = _modules()
    return modules, {m: _imports(m, p, modules) for m, p in modules.items()}


def test_every_module_is_in_one_layer():
    layers = _layers()
    missing = sorted(set(_modules()) - set(layers))
    assert not missing, f"docs/architecture.md's layers do not name {missing}"


def test_imports_only_point_down():
    layers = _layers()
    modules, graph = _graph()
    wrong = []
    for module, imports in graph.items():
        for target, line, _ in imports:
            if target == module:
                continue
            # a package's __init__ re-exports its own modules (tuner.engines.ENGINES)
            if target.startswith(module + ".") and modules[module].name == "__init__.py":
                continue
            # tuner/__init__.py names everything lazily (PEP 562), at first use
            if module == "tuner":
                continue
            if layers[target] > layers[module]:
                wrong.append(f"{modules[module].relative_to(ROOT)}:{line} imports {target} "
                             f"(layer {layers[module]} -> {layers[target]})")
    assert not wrong, "imports that point up:\n" + "\n".join(wrong)


def test_no_import_cycles():
    modules, graph = _graph()
    edges = {m: {t for t, _, top in imports if top and t != m and not (
        t.startswith(m + ".") and modules[m].name == "__init__.py")}
        for m, imports in graph.items()}
    # a package imports its parent's __init__ when a module imports it: that is not a cycle
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for t in sorted(edges.get(m, ())):
            if state.get(t) == "open":
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = "done"

    for m in sorted(edges):
        if m not in state:
            visit(m)
    assert not cycles, "module-level import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_checker_sees_an_upward_import(tmp_path):
    # the checker itself: an import of the CLI from the loop layer is caught
    modules = _modules()
    fake = tmp_path / "loop.py"
    fake.write_text("from tuner import simulate\ndef f():\n    from tuner.cli import main\n")
    found = _imports("tuner.loop", fake, {**modules, "tuner.loop": fake})
    layers = _layers()
    assert [(t, top) for t, _, top in found] == [("tuner.simulator", True), ("tuner.cli", False)]
    assert layers["tuner.cli"] > layers["tuner.loop"]
