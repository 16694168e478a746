"""Other tools read our BVH and glTF files as we meant them: Blender's importers (bpy 5.0.1),
bvhio, three.js (BVHLoader, GLTFLoader in Node) and the Khronos glTF validator.

Each tool runs in its own process (tests/tools/, tools/node/) and prints world joint
positions per frame, compared here with the Motion's joints.
"""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from posegen.exporters.bvh import reader as bvh
from posegen.exporters.bvh.writer import write_bvh
from posegen.exporters.gltf.reader import read_glb
from posegen.exporters.gltf.writer import animation_names, write_glb

from posegen_core import Generator
from posegen_core.geometry.skeleton import JOINT_NAMES
from posegen_core.motion import retarget

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NODE_TOOLS = os.path.join(ROOT, "tools", "node")
TOOLS = os.path.join(ROOT, "tests", "tools")


def node_tool(script: str, *args: str) -> dict:
    if not os.path.isdir(os.path.join(NODE_TOOLS, "node_modules", "three")) or shutil.which("node") is None:
        pytest.fail("node or tools/node/node_modules missing: run `make install`")
    r = subprocess.run(["node", os.path.join(NODE_TOOLS, script), *args], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return [json.loads(line) for line in r.stdout.splitlines() if line.strip()]


def blender_positions(path: str, fps: float | None = None) -> dict:
    args = [sys.executable, os.path.join(TOOLS, "blender_positions.py"), path] + ([str(int(fps))] if fps else [])
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    line = next(line for line in r.stdout.splitlines() if line.startswith("POSITIONS"))
    return json.loads(line[len("POSITIONS"):])


def in_smpl_order(names: list[str], frames) -> np.ndarray:
    """(T, J, 3) tool positions by tool joint name -> (T, 24, 3) in SMPL order."""
    a = np.asarray(frames, dtype=np.float64)
    return a[:, [names.index(n) for n in JOINT_NAMES]]


@pytest.fixture(scope="module")
def generated():
    return Generator.load().generate("walk", n=2, frames=40, seed=3)


@pytest.fixture
def real_clip(sample_dir):
    return retarget.to_smpl24(bvh.read(os.path.join(sample_dir, "dataset-2_raise-up-both-hands_normal_001.bvh")))


@pytest.mark.parametrize("order,units", [("ZXY", "m"), ("XYZ", "cm")])
def test_bvh_reads_the_same_in_blender_bvhio_and_threejs(tmp_path, generated, real_clip, order, units):
    scale = 100.0 if units == "cm" else 1.0
    for motion in (generated[0], real_clip):
        path = write_bvh(motion, str(tmp_path / "m.bvh"), order=order, units=units)
        ours = bvh.read(path)
        assert np.abs(ours.world_positions[:, [ours.index(n) for n in JOINT_NAMES]] / scale - motion.joints).max() < 1e-4

        got = blender_positions(path)
        frames = got["animations"][next(iter(got["animations"]))]
        blender = in_smpl_order(got["names"], frames) / scale
        assert blender.shape == motion.joints.shape and abs(got["fps"] - motion.fps) < 1e-6
        assert np.abs(blender - motion.joints).max() < 1e-4, "Blender's BVH importer"

        r = subprocess.run([sys.executable, os.path.join(TOOLS, "bvhio_positions.py"), path], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        got = json.loads(r.stdout)
        assert np.abs(in_smpl_order(got["names"], got["frames"]) / scale - motion.joints).max() < 1e-4, "bvhio"

        (got,) = node_tool("three_positions.mjs", path, str(motion.fps))
        three = in_smpl_order(got["names"], got["frames"]) / scale
        assert three.shape == motion.joints.shape
        assert np.abs(three - motion.joints).max() < 1e-4, "three.js BVHLoader"


def test_glb_passes_the_khronos_validator_with_no_issues(tmp_path, generated, real_clip):
    paths = [write_glb(generated, str(tmp_path / "two.glb")),
             write_glb(generated[0], str(tmp_path / "bones.glb"), body=False),
             write_glb(real_clip, str(tmp_path / "clip.glb"), naming="mixamo")]
    reports = node_tool("validate_gltf.mjs", *paths)
    assert len(reports) == 3
    for report in reports:
        assert (report["errors"], report["warnings"]) == (0, 0), report
    # With a body every node and the skin are used; the bare skeleton's skin (kept so that
    # importers build an armature) is used by no mesh: an info.
    assert reports[0]["infos"] == reports[2]["infos"] == 0, reports
    assert {m["code"] for m in reports[1]["messages"]} == {"UNUSED_OBJECT"}, reports[1]


def test_glb_without_a_body_imports_as_an_armature_in_both_blenders(tmp_path, generated):
    """The bare skeleton carries its skin, from which Blender's glTF importer builds an
    armature (plain nodes would come in as 24 empties): bpy 5.0.1 and Debian's 3.4.1."""
    path = write_glb(generated[0], str(tmp_path / "bones.glb"), body=False)
    blender = shutil.which("blender")
    if blender is None:
        pytest.fail("Debian's blender is missing: run `make install` (apt-get install blender python3-numpy)")
    runs = {"bpy": [sys.executable, os.path.join(TOOLS, "blender_positions.py"), path, "20"],
            "blender 3.4": [blender, "-b", "--factory-startup", "--python", os.path.join(TOOLS, "blender_positions.py"), "--",
                            path, "20"]}
    for which, command in runs.items():
        r = subprocess.run(command, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, (which, r.stdout[-2000:] + r.stderr[-2000:])
        got = json.loads(next(line for line in r.stdout.splitlines() if line.startswith("POSITIONS"))[len("POSITIONS"):])
        (name,) = got["animations"]  # 3.4 names it after the armature too: "walk_PoseGen skeleton"
        joints = in_smpl_order(got["names"], got["animations"][name])
        assert name.startswith("walk") and len(got["names"]) == 24 and np.abs(joints - generated[0].joints).max() < 1e-4, which


def test_glb_reads_the_same_in_blender_threejs_and_our_reader(tmp_path, generated):
    path = write_glb(generated, str(tmp_path / "walks.glb"))
    ours = read_glb(path)
    names = animation_names(generated)  # the action and the style each drew, numbered
    assert names == ["_".join(x for x in ("walk", m.style) if x) + f"_{i:03d}" for i, m in enumerate(generated)]
    assert [m.metadata["animation"] for m in ours] == names
    for m, back in zip(generated, ours):
        assert back.fps == m.fps and np.abs(back.joints - m.joints).max() < 1e-4

    got = blender_positions(path, fps=generated[0].fps)
    assert sorted(got["animations"]) == sorted(names)
    for m, name in zip(generated, names):
        blender = in_smpl_order(got["names"], got["animations"][name])
        assert blender.shape == m.joints.shape
        assert np.abs(blender - m.joints).max() < 1e-4, f"Blender's glTF importer, {name}"

    for k, m in enumerate(generated):
        (got,) = node_tool("three_positions.mjs", path, str(m.fps), str(k))
        assert got["animations"] == names
        assert np.abs(in_smpl_order(got["names"], got["frames"]) - m.joints).max() < 1e-4, "three.js GLTFLoader"


def test_vrma_plays_in_three_vrm_as_the_motion(tmp_path, generated):
    """A generated walk as a VRM animation: the Khronos validator finds no error or warning, and
    three-vrm's VRMAnimationLoaderPlugin reads 22 humanoid bones (all but SMPL's hand points)
    whose normalized rotations are the Motion's own (the file's rest is PoseGen's T-pose), the
    hips' translation its root, over the motion's duration; PoseGen reads it back by its map."""
    from posegen.exporters.gltf.writer import write_vrma

    from posegen_core.geometry.kinematics import rest_joint_positions

    motion = generated[0]
    path = write_vrma(motion, str(tmp_path / "walk.vrma"))
    (report,) = node_tool("validate_gltf.mjs", path)
    assert report["errors"] == report["warnings"] == 0, report["messages"]
    (got,) = node_tool("three_vrm_animation.mjs", path)
    mapped = {j: b for j, b in retarget.VRM_BONES.items() if not j.endswith("_hand")}
    assert sorted(got["rotation"]) == sorted(mapped.values()) and list(got["translation"]) == ["hips"]
    assert got["duration"] == pytest.approx((motion.num_frames - 1) / motion.fps, abs=1e-6)
    ours_xyzw = motion.local_quat_wxyz[..., [1, 2, 3, 0]]
    for joint, bone in mapped.items():
        theirs = np.asarray(got["rotation"][bone]["values"])
        dot = np.abs(np.sum(theirs * ours_xyzw[:, JOINT_NAMES.index(joint)], axis=-1))
        assert (dot > 1 - 1e-6).all(), bone
    assert np.abs(np.asarray(got["translation"]["hips"]["values"]) - motion.root_translation).max() < 1e-6
    assert np.allclose(got["restHipsPosition"], rest_joint_positions(motion.rest_offsets)[0], atol=1e-6)
    (back,) = read_glb(path)
    assert np.abs(back.joints[:, :22] - retarget.canonical_facing(motion.joints)[:, :22]).max() < 1e-4


def test_root_motion_reads_in_blender_three_and_the_validator(tmp_path, generated):
    """--root-motion: a root joint on the floor under the pelvis, turning with the body, the
    pelvis animated relative to it; Blender's BVH and glTF importers and three.js find the
    root bone and the same joints, the Khronos validator no error or warning."""
    from posegen_core.motion import directing

    motion = directing.with_root_motion(directing.follow_path(generated[0], directing.make_path([[0, 0], [0, 2], [2, 2]])))
    root_position, _ = directing.root_motion_track(motion)
    for path in (write_bvh(motion, str(tmp_path / "root.bvh")), write_glb(motion, str(tmp_path / "root.glb"))):
        got = blender_positions(path, motion.fps)
        frames = np.asarray(next(iter(got["animations"].values())))
        assert got["names"][0] == "root", got["names"][:3]
        assert np.abs(in_smpl_order(got["names"], frames) - motion.joints).max() < 1e-4, path
        assert np.abs(frames[:, 0] - root_position).max() < 1e-4  # on the floor, under the pelvis
        assert np.abs(read_glb(path)[0].joints - motion.joints).max() < 1e-4 if path.endswith(".glb") else True
    (report,) = node_tool("validate_gltf.mjs", str(tmp_path / "root.glb"))
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]
    (got,) = node_tool("three_positions.mjs", str(tmp_path / "root.bvh"), str(motion.fps))
    assert got["names"][0] == "root" and np.abs(in_smpl_order(got["names"], got["frames"]) - motion.joints).max() < 1e-4
