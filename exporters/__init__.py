"""PoseGen's file formats, one package a format, each reader beside its writer:

    bvh/     BVH files: reader (any skeleton's, for retargeting) and writer
    gltf/    glTF binary: reader (.glb, .vrm, .vrma of other tools) and writer (.glb with the
             body mesh, VRM animation .vrma)
    guides/  pose guides for image models: OpenPose keypoints, DWPose drawings, body maps, video
    fbx.py   FBX through Blender's own exporter and importer
    body.py  the body mesh and capsules the glTF writer and the body maps share
    preview.py  the stick-figure strip (pillow)
"""
