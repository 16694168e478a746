"""BVH files: reader.py reads any skeleton's (retargeting makes it SMPL), writer.py writes PoseGen's rig."""
