"""Pose guides for image and video models: OpenPose keypoint JSON and DWPose drawings
(openpose.py, pose_drawing.py), depth, normal and part maps (body_maps.py), PNG and MP4 writing,
and the guide options' command-line arguments (guide_args.py)."""
