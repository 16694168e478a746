"""glTF writer and reader, pose guides, and the format dispatch behind `posegen generate
--format` and `posegen convert`."""
import json
import os
import struct

import numpy as np
import pytest
from PIL import Image
from posegen.exporters.bvh import reader as bvh
from posegen.exporters.gltf.reader import read_glb
from posegen.exporters.gltf.writer import GltfError, motions_to_glb, write_glb
from posegen.exporters.guides import openpose, pose_drawing

from posegen.cli import main
from posegen.formats import FormatError, parse_formats, read_motions
from posegen.pipeline import convert
from posegen_core import Motion
from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS, JOINT_NAMES
from posegen_core.motion import retarget
from tests.test_bvh_writer import some_motion


def glb_json(data: bytes) -> dict:
    (length,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20:20 + length])


def test_glb_layout_skin_and_animations():
    a, b = some_motion(), some_motion()
    gltf = glb_json(motions_to_glb([a, b]))
    names = [n["name"] for n in gltf["nodes"]]
    assert names[:24] == list(JOINT_NAMES) and names[24] == "PoseGen body"
    assert gltf["skins"][0]["joints"] == list(range(24))
    assert [x["name"] for x in gltf["animations"]] == ["motion_000", "motion_001"]
    for anim in gltf["animations"]:
        assert len(anim["channels"]) == 25 and {s["interpolation"] for s in anim["samplers"]} == {"LINEAR"}
        paths = {(c["target"]["node"], c["target"]["path"]) for c in anim["channels"]}
        assert (0, "translation") in paths and all((j, "rotation") in paths for j in range(24))
    prim = gltf["meshes"][0]["primitives"][0]
    assert {"POSITION", "NORMAL", "JOINTS_0", "WEIGHTS_0"} <= set(prim["attributes"])


def test_body_mesh_moves_with_its_bones():
    """Skinning by the file's own data: every body vertex stays at a fixed distance from the
    joint it is bound to, in every frame."""
    from posegen.exporters.body import body_mesh

    from posegen_core.geometry.kinematics import rest_joint_positions, rig_world_matrices

    motion = some_motion()
    verts, normals, faces, joint = body_mesh(motion.rest_offsets)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0) and faces.max() < len(verts)
    bind = rest_joint_positions(motion.rest_offsets)
    world = rig_world_matrices(motion.local_quat_wxyz)  # (T, 24, 3, 3)
    local = verts - bind[joint]
    posed = motion.joints[:, joint] + np.einsum("tvij,vj->tvi", world[:, joint], local)
    assert np.allclose(np.linalg.norm(posed - motion.joints[:, joint], axis=-1), np.linalg.norm(local, axis=-1))
    # The feet stand on the floor at rest (the lowest joint's height), not through it (they were
    # 2-6 cm below: the feet looked cut off), and the head is the highest part.
    floor = bind[:, 1].min()
    assert -1e-6 < verts[:, 1].min() - floor < 0.005 and joint[np.argmax(verts[:, 1])] == JOINT_NAMES.index("head")
    feet = [JOINT_NAMES.index(f"{side}_{part}") for side in ("left", "right") for part in ("ankle", "foot")]
    assert np.isin(joint[verts[:, 1] < floor + 0.005], feet).all()  # the feet's capsules touch it, nothing else


def test_glb_bad_input_writes_nothing(tmp_path):
    motion = some_motion()
    other = Motion.from_rotations(motion.root_translation, motion.local_quat_wxyz, DEFAULT_REST_OFFSETS * 1.1, motion.fps)
    with pytest.raises(GltfError, match="no motions"):
        write_glb([], str(tmp_path / "a.glb"))
    with pytest.raises(GltfError, match="another rest skeleton"):
        write_glb([motion, other], str(tmp_path / "a.glb"))
    with pytest.raises(GltfError, match="not a Motion"):
        write_glb([motion, np.zeros(3)], str(tmp_path / "a.glb"))
    with pytest.raises(FileNotFoundError, match="output folder does not exist"):
        write_glb(motion, str(tmp_path / "missing" / "a.glb"))
    assert os.listdir(tmp_path) == []
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"not a glb at all")
    with pytest.raises(GltfError, match="bad.glb: not a binary glTF"):
        read_glb(str(bad))


def glb_with_json(data: bytes, gltf: dict) -> bytes:
    """The glb `data` with its JSON chunk replaced by `gltf` (the binary chunk kept)."""
    (length,) = struct.unpack_from("<I", data, 12)
    binary = data[20 + length:]
    text = json.dumps(gltf).encode()
    text += b" " * ((-len(text)) % 4)
    return b"".join([struct.pack("<4sII", b"glTF", 2, 20 + len(text) + len(binary)),
                     struct.pack("<I4s", len(text), b"JSON"), text, binary])


def unreal_named(gltf: dict) -> None:
    """Rename a PoseGen glb's nodes as the Unreal mannequin's bones (helper_ for the joints it lacks)."""
    for node in gltf["nodes"]:
        node["name"] = retarget.UNREAL_MAP.get(node["name"], "helper_" + node["name"])


def _walk():
    from posegen_core.sampler.generator import Generator

    return Generator.load().generate("walk", frames=30, seed=2)[0]


def test_glb_nodes_above_the_skeleton_place_it(tmp_path):
    """A skeleton under a turned, scaled and moved node (as an FBX import's armature reaches a
    glTF through Blender): its joints are where the whole node chain puts them."""
    from posegen_core.geometry.rotations import axis_angle_to_matrix, matrix_to_quat_xyzw

    motion = _walk()
    data = motions_to_glb(motion, body=False, naming="mixamo")
    gltf = glb_json(data)
    turn = axis_angle_to_matrix(np.array([0.0, 0.7, 0.0]))
    gltf["nodes"].append({"name": "Armature", "children": [0], "rotation": matrix_to_quat_xyzw(turn).tolist(),
                          "scale": [0.5, 0.5, 0.5], "translation": [1.0, 0.0, -2.0]})
    gltf["scenes"][0]["nodes"] = [len(gltf["nodes"]) - 1]
    path = tmp_path / "turned.glb"
    path.write_bytes(glb_with_json(data, gltf))
    (back,) = read_glb(str(path))
    assert np.abs(back.joints - (0.5 * motion.joints @ turn.T + [1.0, 0.0, -2.0])).max() < 1e-4


def test_glb_of_another_skeleton_is_retargeted_as_a_bvh_is(tmp_path, capsys):
    """A glb whose skeleton PoseGen did not name (Unreal's mannequin names, a weapon bone, a
    root node above the pelvis) reads through the retargeting: SMPL joints facing +Z at frame
    0, the hands made up from the wrists; a skeleton no map knows needs --joint-map."""
    motion = _walk()
    data = motions_to_glb(motion, body=False)
    gltf = glb_json(data)
    unreal = {j: v for j, v in retarget.UNREAL_MAP.items()}
    for node in gltf["nodes"]:
        node["name"] = unreal.get(node["name"], "unmapped_" + node["name"])
    hand_r = JOINT_NAMES.index("right_wrist")
    gltf["nodes"].append({"name": "weapon_r", "translation": [0.0, 0.1, 0.0]})
    gltf["nodes"][hand_r].setdefault("children", []).append(len(gltf["nodes"]) - 1)
    gltf["nodes"].append({"name": "root", "children": [0]})
    gltf["scenes"][0]["nodes"] = [len(gltf["nodes"]) - 1]
    path = tmp_path / "mannequin.glb"
    path.write_bytes(glb_with_json(data, gltf))
    (back,) = read_glb(str(path))
    assert back.metadata["retarget"]["joint_map"]["left_knee"] == "calf_l"
    want = retarget.canonical_facing(motion.joints)
    hands = [JOINT_NAMES.index("left_hand"), JOINT_NAMES.index("right_hand")]
    body = [j for j in range(24) if j not in hands]
    assert np.abs(back.joints[:, body] - want[:, body]).max() < 1e-4

    for node in gltf["nodes"]:
        node["name"] = "bone_" + node["name"]  # a naming no known map has
    path.write_bytes(glb_with_json(data, gltf))
    assert main(["convert", str(path), str(tmp_path / "x.bvh")]) == 2
    assert "skeleton not recognised" in capsys.readouterr().err and not (tmp_path / "x.bvh").exists()
    joint_map = tmp_path / "map.json"
    joint_map.write_text(json.dumps({j: "bone_" + v for j, v in unreal.items()}))
    assert main(["convert", str(path), str(tmp_path / "x.bvh"), "--joint-map", str(joint_map)]) == 0
    again = read_motions(str(tmp_path / "x.bvh"))[0]
    assert np.abs(again.joints[:, body] - want[:, body]).max() < 1e-3


@pytest.mark.parametrize("problem", ["two parents", "cycle"])
def test_glb_node_trees_that_are_not_trees_are_refused(tmp_path, problem):
    data = motions_to_glb(some_motion(), body=False)
    gltf = glb_json(data)
    if problem == "two parents":
        gltf["nodes"][2].setdefault("children", []).append(4)  # left_knee, left_hip's child, under right_hip too
        match = "nodes\\[4\\] has two parents"
    else:  # two nodes, each the other's only child
        n = len(gltf["nodes"])
        gltf["nodes"] += [{"name": "a", "children": [n + 1]}, {"name": "b", "children": [n]}]
        match = "is its own ancestor"
    path = tmp_path / "bad.glb"
    path.write_bytes(glb_with_json(data, gltf))
    with pytest.raises(GltfError, match=match):
        read_glb(str(path))


def test_glb_samplers_interpolate_as_gltf_says():
    """LINEAR rotations by slerp (a quarter of the way through a 90-degree turn is 22.5
    degrees, where component-wise blending gives 20.7), STEP holds the key before, CUBICSPLINE
    is glTF's Hermite spline (it reproduces t^3 from its keys and tangents)."""
    from posegen.exporters.gltf.reader import _sample

    times = np.array([0.0, 1.0, 2.0])
    turn = np.array([[[0.0, 0.0, 0.0, 1.0]], [[0.0, np.sin(np.pi / 4), 0.0, np.cos(np.pi / 4)]], [[0.0, 1.0, 0.0, 0.0]]])
    q = _sample((times, turn, "LINEAR"), np.array([0.25]), rotation=True)[0]
    assert np.degrees(2 * np.arctan2(q[1], q[3])) == pytest.approx(22.5, abs=1e-9)
    steps = np.array([[[1.0]], [[2.0]], [[3.0]]])
    assert _sample((times, steps, "STEP"), np.array([-1.0, 0.0, 0.99, 1.0, 1.5, 5.0]))[:, 0].tolist() == [1, 1, 1, 2, 2, 3]
    cubic = np.stack([3 * times**2, times**3, 3 * times**2], axis=1)[..., None]  # in-tangent, value, out-tangent
    at = np.linspace(-0.5, 2.5, 31)
    assert np.allclose(_sample((times, cubic, "CUBICSPLINE"), at)[:, 0], np.clip(at, 0, 2) ** 3)


def test_glb_sampler_with_an_unknown_interpolation_is_refused(tmp_path):
    data = motions_to_glb(some_motion(), body=False)
    gltf = glb_json(data)
    gltf["animations"][0]["samplers"][3]["interpolation"] = "BEZIER"
    path = tmp_path / "bad.glb"
    path.write_bytes(glb_with_json(data, gltf))
    with pytest.raises(GltfError, match="samplers\\[3\\].interpolation is 'BEZIER'; valid: LINEAR, STEP, CUBICSPLINE"):
        read_glb(str(path))


@pytest.mark.parametrize("case", ["hidden helper", "mapped joint", "far away"])
def test_glb_joints_scaled_to_nothing_or_far_away(tmp_path, case):
    """A helper bone scaled to nothing (as riggers hide bones) is no obstacle; a mapped joint
    scaled to nothing, or a skeleton 1e30 from the origin, is refused naming the node."""
    data = motions_to_glb(_walk(), body=False)
    gltf = glb_json(data)
    unreal_named(gltf)
    if case == "hidden helper":
        gltf["nodes"][JOINT_NAMES.index("left_hand")]["scale"] = [0.0, 0.0, 0.0]  # helper_left_hand: no map takes it
    elif case == "mapped joint":
        gltf["nodes"][JOINT_NAMES.index("left_knee")]["scale"] = [0.0, 0.0, 0.0]
    else:
        gltf["nodes"][0]["translation"] = [1e30, 0.0, 0.0]
    path = tmp_path / "odd.glb"
    path.write_bytes(glb_with_json(data, gltf))
    if case == "hidden helper":
        (motion,) = read_glb(str(path))
        assert np.isfinite(motion.joints).all() and motion.num_frames == 30
    elif case == "mapped joint":
        with pytest.raises(GltfError, match="nodes\\[4\\] \\(calf_l\\) is scaled to nothing"):
            read_glb(str(path))
    else:
        with pytest.raises(GltfError, match="nodes\\[0\\] \\(pelvis\\) lies 1e\\+30 from the origin"):
            read_glb(str(path))


def test_glb_with_a_deep_tree_of_helpers_and_an_endless_animation(tmp_path):
    """20,000 helper nodes chained below a hand (in the skin, as a hostile or careless file may
    have them) read as the walk they hang from; an animation whose keys span 1e7 s is refused
    before anything the size of its frames is made."""
    motion = _walk()
    data = motions_to_glb(motion, body=False)
    gltf = glb_json(data)
    unreal_named(gltf)
    first = len(gltf["nodes"])
    chain = [{"name": f"chain_{k}", "translation": [0.0, 0.001, 0.0], "children": [first + k + 1]} for k in range(20_000)]
    chain[-1].pop("children")
    gltf["nodes"] += chain
    gltf["nodes"][JOINT_NAMES.index("left_wrist")].setdefault("children", []).append(first)
    gltf["skins"] = [{"joints": list(range(len(gltf["nodes"])))}]
    path = tmp_path / "deep.glb"
    path.write_bytes(glb_with_json(data, gltf))
    (back,) = read_glb(str(path))
    assert np.abs(back.joints[:, :22] - retarget.canonical_facing(motion.joints)[:, :22]).max() < 1e-4

    gltf = glb_json(data)
    gltf["animations"][0].pop("extras")  # no recorded rate: it comes from the keys
    times = gltf["accessors"][gltf["animations"][0]["samplers"][0]["input"]]
    binary = bytearray(data[20 + struct.unpack_from("<I", data, 12)[0] + 8:])
    view = gltf["bufferViews"][times["bufferView"]]
    last = view.get("byteOffset", 0) + times.get("byteOffset", 0) + 4 * (times["count"] - 1)
    struct.pack_into("<f", binary, last, 1e7)
    times["max"] = [1e7]
    chunk = struct.pack("<I4s", len(binary), b"BIN\0") + bytes(binary)
    text = json.dumps(gltf).encode()
    text += b" " * ((-len(text)) % 4)
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 20 + len(text) + len(chunk)) + struct.pack("<I4s", len(text), b"JSON")
                     + text + chunk)
    with pytest.raises(GltfError, match="animations\\[0\\] lasts 1e\\+07 s: .* beyond the 200000"):
        read_glb(str(path))


@pytest.mark.parametrize("edit, message", [
    (lambda g: g["nodes"][22].update(name=7), None),  # a name that is not a string (an unmapped helper): unnamed
    (lambda g: g["animations"][0]["channels"][0]["target"].update(path=["rotation"]), None),  # not a path: ignored
    (lambda g: g["animations"][0]["extras"].update(fps=10**30), "extras.fps must be a number of frames per second"),
    (lambda g: g["nodes"][0].update(translation=[10**400, 0, 0]), "nodes\\[0\\].translation holds non-finite values"),
], ids=["name", "path", "fps", "huge-int"])
def test_glb_json_values_of_the_wrong_kind(tmp_path, edit, message):
    """Values a careless or hostile writer puts in the JSON read or fail with a message, never a
    traceback (found by mutating an Unreal-named glb: 36 tracebacks in 800 files before)."""
    data = motions_to_glb(_walk(), body=False)
    gltf = glb_json(data)
    unreal_named(gltf)
    edit(gltf)
    path = tmp_path / "odd.glb"
    path.write_bytes(glb_with_json(data, gltf))
    if message is None:
        (motion,) = read_glb(str(path))
        assert np.isfinite(motion.joints).all()
    else:
        with pytest.raises(GltfError, match=message):
            read_glb(str(path))


def test_vrma_of_a_motion_at_rest_in_an_a_pose_is_written_in_the_t_pose(tmp_path):
    """VRM reads a VRM animation's rotations against a T-pose rest: a motion whose rest holds
    the arms 45 degrees down (a character's A-pose) is fitted onto SMPL's T-pose, its joints
    kept (to the fit's 1e-4 m)."""
    from posegen.exporters.gltf.writer import is_t_pose, write_vrma

    from posegen_core.geometry.rotations import axis_angle_to_matrix

    walk = _walk()
    a_pose = walk.rest_offsets.copy()
    for side, sign in (("left", -1.0), ("right", 1.0)):
        down = axis_angle_to_matrix(np.array([0.0, 0.0, sign * np.pi / 4]))
        for part in ("elbow", "wrist", "hand"):
            a_pose[JOINT_NAMES.index(f"{side}_{part}")] = down @ a_pose[JOINT_NAMES.index(f"{side}_{part}")]
    motion = Motion.from_joints(walk.joints, walk.fps, rest_offsets=a_pose)
    assert is_t_pose(walk.rest_offsets) and not is_t_pose(motion.rest_offsets)
    path = write_vrma(motion, str(tmp_path / "a.vrma"))
    nodes = glb_json(open(path, "rb").read())["nodes"]
    elbow = np.asarray(nodes[JOINT_NAMES.index("left_elbow")]["translation"])
    assert np.allclose(elbow / np.linalg.norm(elbow), [1.0, 0.0, 0.0], atol=1e-6)  # the arm out, as VRM expects
    (back,) = read_glb(path)
    assert np.abs(back.joints[:, :22] - retarget.canonical_facing(motion.joints)[:, :22]).max() < 1e-4


def test_unwritable_folder(tmp_path):
    """A read-only folder (root may write anywhere, except into sysfs)."""
    folder = "/sys" if os.geteuid() == 0 else str(tmp_path)
    os.chmod(tmp_path, 0o500)
    try:
        for write in (lambda p: write_glb(some_motion(), p), lambda p: openpose.write_pose_guides(some_motion(), p)):
            with pytest.raises(PermissionError, match="not writable"):
                write(os.path.join(folder, "out.glb"))
    finally:
        os.chmod(tmp_path, 0o700)
    assert os.listdir(tmp_path) == []


def test_nan_and_empty_motions_are_refused_before_writing():
    motion = some_motion()
    joints = motion.joints.copy()
    joints[3, 5, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        Motion.from_joints(joints, fps=20)
    with pytest.raises(ValueError, match="zero frames"):
        Motion.from_joints(np.zeros((0, 24, 3)), fps=20)


def test_camera_projection_and_orientation():
    cam = openpose.PinholeCamera(width=640, height=480, focal=500.0, position=(0.0, 1.0, 3.0), target=(0.0, 1.0, 0.0))
    px, vis = cam.project(np.array([[0.0, 1.0, 0.0], [0.5, 1.0, 0.0], [0.0, 2.0, 0.0], [0.0, 1.0, 5.0]]))
    assert np.allclose(px[0], [320, 240]) and vis[0]
    assert np.allclose(px[1], [320 + 500 * 0.5 / 3, 240]) and np.allclose(px[2], [320, 240 - 500 / 3])
    assert not vis[3]  # behind the camera
    with pytest.raises(openpose.PoseGuideError, match="same point"):
        openpose.PinholeCamera(position=(0, 1, 0), target=(0, 1, 0))


def test_openpose_keypoints_layouts(sample_dir):
    motion = retarget.to_smpl24(bvh.read(os.path.join(sample_dir, "dataset-2_walk_normal_001.bvh")))
    cam = openpose.fit_camera(motion)
    coco, body25 = openpose.keypoints_2d(motion, cam, "coco18"), openpose.keypoints_2d(motion, cam, "body25")
    assert coco.shape == (motion.num_frames, 18, 3) and body25.shape == (motion.num_frames, 25, 3)
    assert (coco[..., 2] == 1).all(), "the fitted camera keeps every keypoint in view"
    names = openpose.LAYOUTS["coco18"]
    c = {n: coco[0, names.index(n), :2] for n in names}
    # The body faces the camera: its right side is on the image's left, the head on top.
    assert c["right_shoulder"][0] < c["left_shoulder"][0] and c["right_hip"][0] < c["left_hip"][0]
    assert c["nose"][1] < c["neck"][1] < 0.5 * (c["right_hip"][1] + c["left_hip"][1]) < c["right_ankle"][1]
    # Shared keypoints agree between layouts; BODY_25's mid hip is the pelvis.
    b_names = openpose.LAYOUTS["body25"]
    for n in names:
        assert np.allclose(body25[:, b_names.index(n)], coco[:, names.index(n)])
    mid = cam.project(motion.joints[:, 0])[0]
    assert np.allclose(body25[:, b_names.index("mid_hip"), :2], mid)
    with pytest.raises(openpose.PoseGuideError, match="valid: coco18, body25"):
        openpose.keypoints_2d(motion, cam, "h36m")


def test_pose_guide_folder(tmp_path, monkeypatch):
    motion = some_motion()
    folder = openpose.write_pose_guides(motion, str(tmp_path / "guides"))
    files = sorted(os.listdir(os.path.join(folder, "coco18")))
    assert len(files) == motion.num_frames and files[0] == "frame_000000_keypoints.json"
    frame = json.load(open(os.path.join(folder, "body25", files[0].replace("coco18", "body25"))))
    assert len(frame["people"]) == 1 and len(frame["people"][0]["pose_keypoints_2d"]) == 75
    kp = np.array(json.load(open(os.path.join(folder, "coco18", files[0])))["people"][0]["pose_keypoints_2d"]).reshape(18, 3)
    img = np.asarray(Image.open(os.path.join(folder, "dwpose", "frame_000000.png")).convert("RGB"))
    assert img.shape == (512, 512, 3) and (img[0, 0] == 0).all()
    for k in range(18):  # each keypoint disc has its OpenPose colour
        x, y = int(kp[k, 0]), int(kp[k, 1])
        assert tuple(img[y, x]) == pose_drawing.DWPOSE_COLOURS[k], k
    # Rewriting replaces the folder; a failure leaves the old one and no temporary folder.
    calls = iter(range(10 ** 6))

    def fail_at_frame_3(*args, **kwargs):
        if next(calls) == 3:
            raise OSError("disk full")
        return np.zeros((512, 512, 3), np.uint8)

    monkeypatch.setattr(pose_drawing, "draw_dwpose_body", fail_at_frame_3)
    with pytest.raises(OSError, match="disk full"):
        openpose.write_pose_guides(motion, folder)
    assert sorted(os.listdir(tmp_path)) == ["guides"] and len(os.listdir(os.path.join(folder, "dwpose"))) == motion.num_frames


def test_formats_and_convert_round_trip(tmp_path, sample_dir):
    assert parse_formats("bvh, GLB,bvh") == ["bvh", "glb"]
    with pytest.raises(FormatError, match="valid: npz, bvh, glb, fbx, vrma, openpose"):
        parse_formats("bvh,fbz")
    src = os.path.join(sample_dir, "dataset-2_walk_normal_001.bvh")  # Bandai-Namco skeleton
    (glb,) = convert(src, str(tmp_path / "walk.glb"))
    (npz,) = convert(glb, str(tmp_path / "walk.npz"))
    (back,) = convert(npz, str(tmp_path / "walk.bvh"))
    original = read_motions(src)[0]
    for path in (glb, npz, back):
        (m,) = read_motions(path)
        assert m.num_frames == original.num_frames and np.abs(m.joints - original.joints).max() < 1e-4, path
    with pytest.raises(FormatError, match="unknown file type '.fbz'"):
        convert(src, str(tmp_path / "walk.fbz"))
    # A VRM animation holds one motion: several go to DST_000.vrma, DST_001.vrma and a manifest.
    from posegen_core.sampler.generator import Generator

    two = write_glb(Generator.load().generate("run", n=2, frames=12, seed=0), str(tmp_path / "two.glb"), body=False)
    written = convert(two, str(tmp_path / "runs.vrma"))
    assert [os.path.basename(p) for p in written] == ["runs_000.vrma", "runs_001.vrma", "runs.manifest.json"]
    for path, m in zip(written, read_motions(two)):
        (back,) = read_motions(path)
        assert np.abs(back.joints[:, :22] - retarget.canonical_facing(m.joints)[:, :22]).max() < 1e-4


def test_cli_generate_every_format_and_errors(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["generate", "--action", "wave-right-hand", "--count", "2", "--frames", "12",
                 "--format", "npz,bvh,glb,vrma,openpose", "--out", str(out), "--naming", "mixamo", "--units", "cm",
                 "--guide-size", "320x240"]) == 0
    listed = capsys.readouterr().out.split()
    assert sorted(os.listdir(out)) == sorted(os.path.basename(p) for p in listed)
    assert len(read_glb(str(out / "wave-right-hand.glb"))) == 2
    assert bvh.read(str(out / "wave-right-hand_001.bvh")).names[0] == "mixamorig:Hips"
    assert Image.open(out / "wave-right-hand_000_openpose" / "dwpose" / "frame_000011.png").size == (320, 240)
    assert main(["generate", "--action", "walk", "--format", "bvh,gif", "--out", str(tmp_path / "none")]) == 2
    assert "valid: npz, bvh, glb, fbx, vrma, openpose" in capsys.readouterr().err and not (tmp_path / "none").exists()
    assert main(["convert", str(tmp_path / "missing.bvh"), str(tmp_path / "x.glb")]) == 2
    assert "no such file" in capsys.readouterr().err
