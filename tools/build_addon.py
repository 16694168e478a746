"""Build the Blender add-on zip: stage blender_addon/ with posegen_core (and its bundled
default model), posegen.exporters and trimesh under lib/, then build and validate the zip with
Blender's own extension tool (blender_ext.py from the bpy module).

    python tools/build_addon.py [--out dist]   -> dist/posegen-<version>.zip (Blender 4.2+ extension),
                                                 dist/posegen-<version>-legacy.zip (3.4-4.1 add-on),
                                                 build/addon/posegen/
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", ".*")
PIPELINE_MODULES = ("options.py", "pipeline.py", "formats.py")


def blender_ext() -> str:
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise SystemExit("build_addon: the bpy module is needed for Blender's extension tool (make install)")
    base = list(spec.submodule_search_locations or [os.path.dirname(spec.origin)])[0]
    version = next(d for d in os.listdir(base) if d[:1].isdigit())
    return os.path.join(base, version, "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py")


def stage(folder: str) -> str:
    """Copy the add-on and what it carries into folder/posegen; returns that path."""
    import trimesh

    target = os.path.join(folder, "posegen")
    shutil.rmtree(target, ignore_errors=True)
    shutil.copytree(os.path.join(ROOT, "blender_addon"), target, ignore=IGNORE)
    lib = os.path.join(target, "lib")
    shutil.copytree(os.path.join(ROOT, "posegen_core"), os.path.join(lib, "posegen_core"), ignore=IGNORE)
    # The exporters go under the project's namespace, as installed (posegen.exporters), without the CLI.
    shutil.copytree(os.path.join(ROOT, "exporters"), os.path.join(lib, "posegen", "exporters"), ignore=IGNORE)
    for module in PIPELINE_MODULES:  # the application layer every front end calls
        shutil.copy2(os.path.join(ROOT, "posegen", module), os.path.join(lib, "posegen", module))
    with open(os.path.join(lib, "posegen", "__init__.py"), "w", encoding="utf-8") as f:
        f.write('"""PoseGen\'s namespace as the Blender add-on carries it: the pipeline and the exporters."""\n')
    # trimesh is pure Python on numpy: its package folder is all the body mesh needs.
    shutil.copytree(os.path.dirname(trimesh.__file__), os.path.join(lib, "trimesh"), ignore=IGNORE)
    return target


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=os.path.join(ROOT, "dist"))
    p.add_argument("--stage", default=os.path.join(ROOT, "build", "addon"))
    args = p.parse_args(argv)
    source = stage(args.stage)
    os.makedirs(args.out, exist_ok=True)
    tool = blender_ext()
    subprocess.run([sys.executable, tool, "build", "--source-dir", source, "--output-dir", args.out], check=True)
    zips = sorted(f for f in os.listdir(args.out) if f.startswith("posegen-") and f.endswith(".zip"))
    path = os.path.join(args.out, zips[-1])
    subprocess.run([sys.executable, tool, "validate", path], check=True)
    print(legacy_zip(source, os.path.join(args.out, zips[-1][:-len(".zip")] + "-legacy.zip")))
    print(path)
    return 0


def legacy_zip(source: str, path: str) -> str:
    """The zip Blender 3.4-4.1's legacy add-on installer takes: the same files under a top
    folder named after the module (posegen/), which the extension layout has not."""
    import zipfile

    tmp = path + ".partial"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for folder, _, files in os.walk(source):
            for f in sorted(files):
                if f.endswith(".pyc") or f.startswith("."):
                    continue
                full = os.path.join(folder, f)
                z.write(full, os.path.join(os.path.basename(source), os.path.relpath(full, source)))
    os.replace(tmp, path)
    return path


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
