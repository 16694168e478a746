"""Blender's own BVH exporter on a BVH file's animation (the baseline of bench_export).

python blender_bvh_export.py IN.bvh OUT.bvh (under the bpy module) imports IN with Blender's
importer, then times bpy.ops.export_anim.bvh over every frame; prints SECONDS <s>.
"""
import sys
import time

import bpy

src, dst = sys.argv[1], sys.argv[2]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_anim.bvh(filepath=src, update_scene_fps=True, update_scene_duration=True, use_fps_scale=False)
scene = bpy.context.scene
started = time.perf_counter()
bpy.ops.export_anim.bvh(filepath=dst, frame_start=scene.frame_start, frame_end=scene.frame_end, root_transform_only=True)
print(f"SECONDS {time.perf_counter() - started:.4f} FRAMES {scene.frame_end - scene.frame_start + 1}")
