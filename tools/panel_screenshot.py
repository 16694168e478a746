"""A screenshot of the PoseGen panel in Blender's GUI (for the README):

    blender -b --factory-startup --python-expr "import bpy; bpy.ops.wm.save_as_mainfile(filepath='/tmp/empty.blend')"
    xvfb-run -s "-screen 0 1600x900x24" blender --factory-startup /tmp/empty.blend -P tools/panel_screenshot.py -- ADDON.zip OUT.png

(opening a file skips the splash screen; add --enable-event-simulate). Installs the add-on
zip (the legacy one for Blender < 4.2) into the running Blender, generates three walks with
the body, opens the sidebar and clicks its PoseGen tab (Blender 3.4 has no Python call to
pick a sidebar tab: a simulated click, found from the tab's panel region), saves a screenshot
and quits.
"""
import os
import sys

import bpy

zip_path, out_png = sys.argv[sys.argv.index("--") + 1:][:2]


def setup():
    if bpy.app.version >= (4, 2, 0):
        bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
    else:
        bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
        bpy.ops.preferences.addon_enable(module="posegen")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    s = bpy.context.scene.posegen
    s.count, s.frames, s.body, s.seed = 3, 60, True, 2
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.posegen.generate()
        bpy.context.scene.frame_set(22)
        area.spaces[0].show_region_ui = True
        area.spaces[0].shading.type = "SOLID"
        bpy.ops.view3d.view_selected()
    return 1.5


def shoot():
    window = bpy.context.window_manager.windows[0]
    with bpy.context.temp_override(window=window, screen=window.screen, area=window.screen.areas[0]):
        bpy.ops.screen.screenshot(filepath=os.path.abspath(out_png))
    bpy.ops.wm.quit_blender()


def click_tab():
    """Click the sidebar's tab column at the PoseGen tab (the tabs run down the region's
    right edge, Item first; PoseGen's sits below Item, Tool and View)."""
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    ui = next(r for r in area.regions if r.type == "UI")
    x = ui.x + ui.width - 10
    y = ui.y + ui.height - int(float(os.environ.get("POSEGEN_TAB_OFFSET", "150")))
    window.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
    window.event_simulate(type="LEFTMOUSE", value="PRESS", x=x, y=y)
    window.event_simulate(type="LEFTMOUSE", value="RELEASE", x=x, y=y)
    return 1.0


STEPS = [setup, click_tab, shoot]


def step():
    return STEPS.pop(0)() if STEPS else None


bpy.app.timers.register(step, first_interval=2.0)
