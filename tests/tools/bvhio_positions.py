"""World joint positions per frame as bvhio computes them: python bvhio_positions.py FILE.bvh
prints {"names": [...], "frames": [[[x, y, z] per joint] per frame]}."""
import json
import sys

import bvhio

root = bvhio.readAsHierarchy(sys.argv[1])
joints = [j for j, _, _ in root.layout()]
frames = []
for f in range(len(root.Keyframes)):
    root.loadPose(f, recursive=True)
    frames.append([list(map(float, j.PositionWorld)) for j in joints])
print(json.dumps({"names": [j.Name for j in joints], "frames": frames}))
