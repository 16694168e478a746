"""Motion (a clip on the rig) and what is done to it: foot lock, retargeting other skeletons,
characters' armatures, directing (paths, loops, given poses, root motion)."""
