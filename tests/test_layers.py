"""The import contract: each layer imports only the layers below it and its allowed
third-party packages, and no module imports itself back through others (no cycles).

    posegen (the CLI)  ->  train (torch), pipeline  ->  exporters (file formats)  ->  posegen_core (numpy)
    blender_addon      ->  pipeline, exporters, posegen_core

pipeline is the application layer every front end calls, posegen.pipeline and
posegen.options (no argparse at import, no bpy): the add-on carries it.

train/ and exporters/ are imported as posegen.train and posegen.exporters; here they go by
their folder names.
"""
import ast
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OURS = ("posegen", "posegen_core", "exporters", "train", "blender_addon")
ALLOWED = {
    "posegen_core": {"posegen_core", "numpy", "threadpoolctl"},
    "exporters": {"exporters", "posegen_core", "numpy", "PIL", "trimesh", "av"},
    "train": {"train", "posegen_core", "numpy", "torch", "matplotlib"},
    "pipeline": {"pipeline", "exporters", "posegen_core", "numpy"},
    "blender_addon": {"blender_addon", "pipeline", "exporters", "posegen_core", "numpy", "bpy", "bpy_extras", "mathutils"},
    # ray: posegen batch's engine (imported when a job runs on it); threadpoolctl: its shards on one BLAS thread
    "posegen": {"posegen", "pipeline", "train", "exporters", "posegen_core", "numpy", "ray", "threadpoolctl"},
}
PIPELINE = ("posegen.pipeline", "posegen.options")


def layer_of(module: str) -> str:
    """The layer of a (folder-based) module name."""
    if any(module == m or module.startswith(m + ".") for m in PIPELINE):
        return "pipeline"
    return module.split(".")[0]


def modules():
    """{module name: path} of every Python file in our packages."""
    found = {}
    for package in OURS:
        for folder, _, files in os.walk(os.path.join(ROOT, package)):
            if "lib" in os.path.relpath(folder, ROOT).split(os.sep):
                continue
            for f in files:
                if f.endswith(".py"):
                    rel = os.path.relpath(os.path.join(folder, f), ROOT)[:-3].replace(os.sep, ".")
                    found[rel.removesuffix(".__init__")] = os.path.join(folder, f)
    return found


def _folder_name(module: str) -> str:
    for sub in ("train", "exporters"):
        if module == f"posegen.{sub}" or module.startswith(f"posegen.{sub}."):
            return module[len("posegen."):]
    return module


def imports_of(name: str, path: str) -> set[str]:
    """Absolute names (folder-based) of everything the module imports, at top level or inside
    functions."""
    with open(path, encoding="utf-8") as f:
        tree = ast.parse(f.read(), path)
    package = name if path.endswith("__init__.py") else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                prefix = ".".join(base + ([node.module] if node.module else []))
                # "from . import x" imports the submodule x
                out.update(f"{prefix}.{a.name}" for a in node.names) if not node.module else out.add(prefix)
            else:
                out.add(node.module)
    return {_folder_name(m) for m in out}


GRAPH = {name: imports_of(name, path) for name, path in modules().items()}


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_each_layer_imports_only_what_it_may(layer):
    bad = []
    for name, imported in GRAPH.items():
        if layer_of(name) != layer:
            continue
        for target in imported:
            top = target.split(".")[0]
            if top in sys.stdlib_module_names or top == "__future__":
                continue
            if layer_of(target) not in ALLOWED[layer]:
                bad.append(f"{name} imports {target}")
    assert not bad, "\n".join(sorted(bad))


def test_no_import_cycles():
    names = set(GRAPH)

    def resolve(target: str) -> str | None:
        while target and target not in names:
            target = target.rpartition(".")[0]
        return target or None

    edges = {n: {r for t in GRAPH[n] if (r := resolve(t)) and r != n} for n in names}
    # A package's __init__ importing its own submodules is not a cycle of the design.
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(n: str, stack: list[str]) -> bool:
        state[n] = 1
        for m in edges[n]:
            if m.startswith(n + ".") or n.startswith(m + "."):
                continue
            if state.get(m) == 1:
                cycle.extend(stack[stack.index(m):] + [m])
                return True
            if m not in state and visit(m, [*stack, m]):
                return True
        state[n] = 2
        return False

    for n in sorted(names):
        if n not in state and visit(n, [n]):
            break
    assert not cycle, " -> ".join(cycle)
