"""The import contract: each layer imports only the layers below it and its allowed
third-party packages, inside posegen_core and exporters each sub-package only those below it,
no module imports itself back through others (no cycles), and the Blender add-on's zip holds
exactly the modules the add-on imports.

    posegen (the CLI)  ->  train (torch), pipeline  ->  exporters (file formats)  ->  posegen_core (numpy)
    blender_addon      ->  pipeline, exporters, posegen_core

pipeline is the application layer every front end calls, posegen.pipeline, posegen.options
and posegen.formats (no argparse at import, no bpy): the add-on carries it.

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
    "train": {"train", "exporters", "posegen_core", "numpy", "torch", "matplotlib"},
    "pipeline": {"pipeline", "exporters", "posegen_core", "numpy"},
    "blender_addon": {"blender_addon", "pipeline", "exporters", "posegen_core", "numpy", "bpy", "bpy_extras", "mathutils"},
    # ray: posegen batch's engine (imported when a job runs on it); threadpoolctl: its shards on one BLAS thread
    "posegen": {"posegen", "pipeline", "train", "exporters", "posegen_core", "numpy", "ray", "threadpoolctl"},
}
PIPELINE = ("posegen.pipeline", "posegen.options", "posegen.formats")
# Inside posegen_core and exporters: what each sub-package (or top module) may import of its own
# package besides itself. posegen_core: geometry <- motion <- sampler, on errors and _io.
# exporters: the formats side by side, glTF and FBX naming joints as BVH does, glTF and the guides
# drawing the same body.
INSIDE = {
    "posegen_core.errors": set(),
    "posegen_core._io": set(),
    "posegen_core.geometry": {"posegen_core.errors"},
    "posegen_core.motion": {"posegen_core.geometry", "posegen_core.errors", "posegen_core._io"},
    "posegen_core.sampler": {"posegen_core.motion", "posegen_core.geometry", "posegen_core.errors"},
    "exporters.body": set(),
    "exporters.preview": set(),
    "exporters.bvh": set(),
    "exporters.gltf": {"exporters.bvh", "exporters.body"},
    "exporters.guides": {"exporters.body"},
    "exporters.fbx": {"exporters.bvh"},
}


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
            else:
                prefix = node.module
            # "from p import x": p, and p.x where x is a submodule (resolve() drops other names)
            out.add(prefix)
            out.update(f"{prefix}.{a.name}" for a in node.names)
    return {_folder_name(m) for m in out}


GRAPH = {name: imports_of(name, path) for name, path in modules().items()}


def resolve(target: str) -> str | None:
    """The module of ours an imported name lives in (None: not ours)."""
    while target and target not in GRAPH:
        target = target.rpartition(".")[0]
    return target or None


def sub_package(module: str) -> str | None:
    """posegen_core.motion.footlock -> posegen_core.motion; None for a package's own __init__
    (which imports its sub-packages) and outside posegen_core and exporters."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] in ("posegen_core", "exporters") and len(parts) > 1 else None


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


def test_each_sub_package_imports_only_those_below_it():
    found = {sub for name in GRAPH if (sub := sub_package(name))}
    assert found == set(INSIDE), "sub-packages not in INSIDE (or gone): " + ", ".join(sorted(found ^ set(INSIDE)))
    bad = []
    for name, imported in GRAPH.items():
        sub = sub_package(name)
        if sub is None:
            continue
        for target in imported:
            module = resolve(target)
            if module is None or module.split(".")[0] != name.split(".")[0]:
                continue
            other = sub_package(module)
            if other != sub and other not in INSIDE[sub]:
                bad.append(f"{name} imports {module}")
    assert not bad, "\n".join(sorted(bad))


def addon_imports() -> set[str]:
    """Our modules the add-on imports, at top level or inside functions, transitively from every
    module of blender_addon/ (with the packages each lives in, which Python imports first)."""
    seen: set[str] = set()
    todo = [name for name in GRAPH if name.split(".")[0] == "blender_addon"]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        parts = name.split(".")
        todo += [p for i in range(1, len(parts)) if (p := ".".join(parts[:i])) in GRAPH]
        todo += [m for target in GRAPH[name] if (m := resolve(target))]
    return seen


def test_the_addon_zip_holds_exactly_what_blender_imports(tmp_path):
    """tools/build_addon.py's staged folder (what both zips are made of): its modules of ours under
    lib/ are those the add-on imports, no train-only or CLI module among them."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("build_addon", os.path.join(ROOT, "tools", "build_addon.py"))
    build_addon = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build_addon)
    lib = os.path.join(build_addon.stage(str(tmp_path)), "lib")
    shipped = set()
    for package in ("posegen", "posegen_core"):
        for folder, _, files in os.walk(os.path.join(lib, package)):
            for f in files:
                if f.endswith(".py"):
                    rel = os.path.relpath(os.path.join(folder, f), lib)[:-3].replace(os.sep, ".")
                    shipped.add(_folder_name(rel.removesuffix(".__init__")))
    imported = {m for m in addon_imports() if m.split(".")[0] != "blender_addon"}
    assert shipped == imported, f"shipped, not imported: {sorted(shipped - imported)}; imported, not shipped: {sorted(imported - shipped)}"


def test_no_import_cycles():
    names = set(GRAPH)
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
