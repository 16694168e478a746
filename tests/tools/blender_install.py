"""The first step of the Blender check scripts beside it: a factory-fresh Blender with the built
add-on zip installed and enabled (bpy 5.0.1: an extension; Debian's Blender 3.4.1: the legacy
zip, through Preferences' add-on installer)."""
import sys

import bpy


def install_addon():
    """(add-on module, zip path, output folder) from the script's arguments: `ZIP OUT_DIR` (bpy
    5.0.1) or `-- LEGACY_ZIP OUT_DIR` (blender -b -P). The add-on puts its packages on sys.path."""
    zip_path, out = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:3]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if bpy.app.version >= (4, 2):
        bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
    else:
        bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
        bpy.ops.preferences.addon_enable(module="posegen")
    addon = next(m for name, m in sys.modules.items() if name.split(".")[-1] == "posegen" and hasattr(m, "operations"))
    return addon, zip_path, out
