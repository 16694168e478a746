"""Hostile and careless input, several hundred cases: mutated BVH, glTF, npz and model files and
bad command lines, each through the CLI in-process. Every case must end in success or in a
one-line error with exit code 2 (never a traceback), and leave behind either a complete output
that PoseGen reads back or nothing (no partial or temporary files)."""
import json
import os
import shutil
import struct

import numpy as np
import pytest
from posegen.exporters.bvh.writer import write_bvh
from posegen.exporters.gltf.writer import write_glb

from posegen.cli import main
from posegen.formats import read_motions
from posegen_core.motion.motion import Motion
from posegen_core.sampler.generator import DEFAULT_MODEL_DIR, Generator

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def motion():
    return Generator.load().generate("walk", n=1, frames=6, seed=1)[0]


@pytest.fixture(scope="module")
def valid_files(motion, tmp_path_factory):
    folder = tmp_path_factory.mktemp("valid")
    paths = {"bvh": str(folder / "m.bvh"), "glb": str(folder / "m.glb"), "npz": str(folder / "m.npz")}
    write_bvh(motion, paths["bvh"])
    write_glb([motion], paths["glb"], body=False)
    motion.save_npz(paths["npz"])
    return {k: open(p, "rb").read() for k, p in paths.items()}


def run_case(argv, capsys, out_files):
    """Run the CLI; check its outcome and what it left in the output folder."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:  # argparse's own usage errors exit 2 with a message
        code = e.code
    err = capsys.readouterr().err
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err, err
    if code == 2:
        assert err.strip(), "an error without a message"
        for f in out_files:
            assert not os.path.exists(f), f"{f} written although the command failed: {err}"
    else:
        for f in out_files:
            read_motions(f) if f.endswith((".npz", ".bvh", ".glb")) else None
    folder = os.path.dirname(out_files[0]) if out_files else None
    if folder and os.path.isdir(folder):
        leftovers = [f for f in os.listdir(folder) if f.startswith(".")]
        assert not leftovers, leftovers
    return code, err


def mutations(data: bytes, seed: int, count: int) -> list[tuple[str, bytes]]:
    """Truncations, byte flips, deleted and duplicated spans of a file's bytes."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        kind = k % 4
        at = int(rng.integers(0, len(data)))
        if kind == 0:
            out.append((f"truncated at {at}", data[:at]))
        elif kind == 1:
            b = bytearray(data)
            for i in rng.integers(0, len(data), 1 + k % 5):
                b[i] = int(rng.integers(0, 256))
            out.append((f"bytes changed near {at}", bytes(b)))
        elif kind == 2:
            span = int(rng.integers(1, 40))
            out.append((f"{span} bytes deleted at {at}", data[:at] + data[at + span:]))
        else:
            span = int(rng.integers(1, 40))
            out.append((f"{span} bytes repeated at {at}", data[:at] + data[at:at + span] + data[at:]))
    return out


# Per input format: (mutation seed, number of cases, the format it is converted to).
MUTATED = {"bvh": (0, 90, "glb"), "glb": (1, 70, "npz"), "npz": (2, 30, "bvh")}


@pytest.mark.parametrize("fmt, case", [(fmt, case) for fmt, (_, count, _) in MUTATED.items() for case in range(count)])
def test_mutated_files(fmt, case, valid_files, tmp_path, capsys):
    seed, count, target = MUTATED[fmt]
    name, data = mutations(valid_files[fmt], seed, count)[case]
    src = tmp_path / f"in.{fmt}"
    src.write_bytes(data)
    out = tmp_path / "out"
    out.mkdir()
    run_case(["convert", src, out / f"x.{target}"], capsys, [str(out / f"x.{target}")])


def _glb_parts(data: bytes) -> tuple[dict, bytes]:
    (json_len,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20:20 + json_len]), data[20 + json_len + 8:]


def _glb(gltf, binary: bytes) -> bytes:
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(binary), 0x004E4942) + binary
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


GLB_EDITS = {
    "no accessors": lambda g: g.pop("accessors"),
    "accessors not a list": lambda g: g.__setitem__("accessors", {"a": 1}),
    "negative accessor offset": lambda g: g["accessors"][1].__setitem__("byteOffset", -16),
    "accessor offset past the view": lambda g: g["accessors"][1].__setitem__("byteOffset", 10 ** 6),
    "huge count": lambda g: g["accessors"][1].__setitem__("count", 10 ** 9),
    "zero count": lambda g: g["accessors"][0].__setitem__("count", 0),
    "count as a string": lambda g: g["accessors"][0].__setitem__("count", "6"),
    "bad componentType": lambda g: g["accessors"][1].__setitem__("componentType", 5130),
    "bad accessor type": lambda g: g["accessors"][1].__setitem__("type", "VEC7"),
    "missing bufferView": lambda g: g["accessors"][1].__setitem__("bufferView", 99),
    "bufferView as a float": lambda g: g["accessors"][1].__setitem__("bufferView", 0.5),
    "view past the binary": lambda g: g["bufferViews"][0].__setitem__("byteLength", 10 ** 7),
    "tiny stride": lambda g: g["bufferViews"][0].__setitem__("byteStride", 1),
    "missing sampler": lambda g: g["animations"][0]["channels"][0].__setitem__("sampler", 500),
    "sampler as a string": lambda g: g["animations"][0]["channels"][0].__setitem__("sampler", "0"),
    "no target": lambda g: g["animations"][0]["channels"][0].pop("target"),
    "channels not a list": lambda g: g["animations"][0].__setitem__("channels", 3),
    "animation not an object": lambda g: g["animations"].__setitem__(0, [1, 2]),
    "node translation of 2": lambda g: g["nodes"][1].__setitem__("translation", [0, 1]),
    "node rotation of strings": lambda g: g["nodes"][1].__setitem__("rotation", ["a", "b", "c", "d"]),
    "node scaled": lambda g: g["nodes"][1].__setitem__("scale", [2, 2, 2]),
    "a child lost": lambda g: g["nodes"][0].__setitem__("children", []),
    "children not a list": lambda g: g["nodes"][0].__setitem__("children", 5),
    "node renamed": lambda g: g["nodes"][3].__setitem__("name", "tail"),
    "nodes not objects": lambda g: g.__setitem__("nodes", [1] * 24),
    "fps zero": lambda g: g["animations"][0]["extras"].__setitem__("fps", 0),
    "fps string": lambda g: g["animations"][0]["extras"].__setitem__("fps", "fast"),
    "input is the rotation accessor": lambda g: g["animations"][0]["samplers"][0].__setitem__("input", 2),
    "output is the time accessor": lambda g: g["animations"][0]["samplers"][1].__setitem__("output", 0),
    "no animations": lambda g: g.pop("animations"),
    "json is a list": None,
}


@pytest.mark.parametrize("edit", sorted(GLB_EDITS))
def test_malformed_glb_fields(edit, valid_files, tmp_path, capsys):
    gltf, binary = _glb_parts(valid_files["glb"])
    if GLB_EDITS[edit] is None:
        gltf = [gltf]
    else:
        GLB_EDITS[edit](gltf)
    src = tmp_path / "in.glb"
    src.write_bytes(_glb(gltf, binary))
    out = tmp_path / "out"
    out.mkdir()
    run_case(["convert", src, out / "x.npz"], capsys, [str(out / "x.npz")])


def test_glb_key_times_all_zero_or_decreasing_are_refused(valid_files, tmp_path, capsys):
    gltf, binary = _glb_parts(valid_files["glb"])
    acc = gltf["accessors"][gltf["animations"][0]["samplers"][0]["input"]]
    view = gltf["bufferViews"][acc["bufferView"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    for times in (np.zeros(acc["count"]), np.arange(acc["count"])[::-1] / 20.0):
        patched = bytearray(binary)
        patched[start:start + 4 * acc["count"]] = times.astype("<f4").tobytes()
        src = tmp_path / "in.glb"
        src.write_bytes(_glb(gltf, bytes(patched)))
        code, err = run_case(["convert", src, tmp_path / "x.npz"], capsys, [str(tmp_path / "x.npz")])
        assert code == 2 and "increase" in err


NPZ_EDITS = {
    "labels as numbers": {"action": np.array(3.5)},
    "metadata not json": {"metadata": np.array("{nope")},
    "fps negative": {"fps": np.array(-20.0)},
    "fps text": {"fps": np.array("fast")},
    "joints of 23": {"joints": np.zeros((6, 23, 3))},
    "quaternions zero": {"local_quat_wxyz": np.zeros((6, 24, 4))},
    "nan joints": {"joints": np.full((6, 24, 3), np.nan)},
    "object array": {"joints": np.array([None] * 3, dtype=object)},
    "no joints": {"joints": None},
    "no fps": {"fps": None},
}


@pytest.mark.parametrize("edit", sorted(NPZ_EDITS))
def test_malformed_npz_fields(edit, valid_files, tmp_path, capsys):
    src = tmp_path / "in.npz"
    src.write_bytes(valid_files["npz"])
    with np.load(src, allow_pickle=False) as d:
        arrays = {k: d[k] for k in d.files}
    for key, value in NPZ_EDITS[edit].items():
        if value is None:
            arrays.pop(key, None)
        else:
            arrays[key] = value
    with open(src, "wb") as f:
        np.savez(f, **arrays)
    run_case(["convert", src, tmp_path / "out.bvh"], capsys, [str(tmp_path / "out.bvh")])


# The full variant holds every kind of weight the sampler reads (IPG and GCN parts too).
FULL_MODEL = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "models", "bandai2-full")


def _model_copy(tmp_path, source=DEFAULT_MODEL_DIR):
    folder = tmp_path / "model"
    shutil.copytree(source, folder)
    return folder


def _rewrite_weights(folder, change):
    import hashlib
    import io

    with np.load(folder / "weights.npz", allow_pickle=False) as d:
        arrays = {k: d[k] for k in d.files}
    change(arrays)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    (folder / "weights.npz").write_bytes(buf.getvalue())
    card = json.loads((folder / "card.json").read_text())
    card["weights_sha256"] = hashlib.sha256(buf.getvalue()).hexdigest()
    (folder / "card.json").write_text(json.dumps(card))


CARD_EDITS = {
    "format_version string": ("format_version", "1"),
    "format_version 2": ("format_version", 2),
    "hidden text": ("model.hidden", "lots"),
    "model a string": ("model", "full"),
    "variant unknown": ("model.variant", "vae"),
    "actions empty": ("actions", []),
    "actions numbers": ("actions", [1, 2]),
    "styles a string": ("styles", "normal"),
    "fps zero": ("fps", 0),
    "fps null": ("fps", None),
    "frames float": ("frames", 60.5),
    "dim_z negative": ("model.dim_z", -3),
    "sha missing": ("weights_sha256", None),
}


@pytest.mark.parametrize("edit", sorted(CARD_EDITS))
def test_malformed_model_cards(edit, tmp_path, capsys):
    folder = _model_copy(tmp_path)
    card = json.loads((folder / "card.json").read_text())
    key, value = CARD_EDITS[edit]
    target = card
    *parents, last = key.split(".")
    for p in parents:
        target = target[p]
    if value is None:
        target.pop(last)
    else:
        target[last] = value
    (folder / "card.json").write_text(json.dumps(card))
    out = tmp_path / "out"
    code, err = run_case(["generate", "--action", "walk", "--frames", "8", "--model", folder, "--out", out],
                         capsys, [str(out / "walk_000.npz")])
    assert code == 2 and str(folder) in err


WEIGHT_EDITS = ["dec_grus.1.weight_hh", "pose_head.joint_weight", "pose_head.gcn.0.adjacency", "prior_embed.weight",
                "feature_std", "rest_offsets", "init_decoder.0.weight", "pose_head.fc.2.bias", "prior_head.logvar.bias",
                "dec_embed.bias"]


@pytest.mark.parametrize("name", WEIGHT_EDITS)
@pytest.mark.parametrize("how", ["shape", "nan", "missing"])
def test_malformed_model_weights(name, how, tmp_path, capsys):
    folder = _model_copy(tmp_path, FULL_MODEL)

    def change(arrays):
        if how == "shape":
            arrays[name] = np.zeros(arrays[name].shape[:-1] + (arrays[name].shape[-1] + 1,), np.float32)
        elif how == "nan":
            arrays[name] = np.full_like(arrays[name], np.nan)
        else:
            del arrays[name]

    _rewrite_weights(folder, change)
    out = tmp_path / "out"
    code, err = run_case(["generate", "--action", "walk", "--frames", "8", "--model", folder, "--out", out],
                         capsys, [str(out / "walk_000.npz")])
    assert code == 2 and name in err


@pytest.mark.parametrize("cut", [0, 10, 100, 1000, 10_000, 100_000])
def test_truncated_model_weights(cut, tmp_path, capsys):
    folder = _model_copy(tmp_path)
    data = (folder / "weights.npz").read_bytes()[:cut]
    (folder / "weights.npz").write_bytes(data)
    out = tmp_path / "out"
    code, err = run_case(["generate", "--action", "walk", "--model", folder, "--out", out], capsys, [str(out / "walk_000.npz")])
    assert code == 2 and "weights.npz" in err


BAD_FLAGS = [
    ["generate", "--action", "walk", "--seed", "-1"],
    ["generate", "--action", "walk", "--count", "0"],
    ["generate", "--action", "walk", "--count", "-3"],
    ["generate", "--action", "walk", "--frames", "0"],
    ["generate", "--action", "walk", "--frames", "-5"],
    ["generate", "--action", "walk", "--frames", "100000"],
    ["generate", "--action", "walk", "--count", "2000", "--frames", "10000"],
    ["generate", "--action", "fly"],
    ["generate", "--action", "walk", "--style", "robot"],
    ["generate", "--action", "walk", "--format", "fbz"],
    ["generate", "--action", "walk", "--format", ""],
    ["generate", "--action", "walk", "--format", "npz,,fbz"],
    ["generate", "--action", "walk", "--format", "openpose", "--guide-size", "100000x100000"],
    ["generate", "--action", "walk", "--format", "openpose", "--guide-size", "0x10"],
    ["generate", "--action", "walk", "--format", "openpose", "--guide-size", "big"],
    ["generate", "--action", "walk", "--format", "openpose", "--guide-fov", "180"],
    ["generate", "--action", "walk", "--euler", "QRS"],
    ["generate", "--action", "walk", "--units", "feet"],
    ["generate", "--action", "walk", "--naming", "unreal"],
    ["generate", "--action", "walk", "--model", "{tmp}/no-such-model"],
    ["generate", "--action", "walk", "--out", "{tmp}/a-file"],
    ["generate", "--action", "walk", "--out", "{tmp}/a-file/below"],
    ["generate", "--action", "walk", "--count", "1", "--out", "{tmp}/dir-glb"],
    ["interpolate", "--from", "walk", "--to", "run", "--every", "0", "--out", "{tmp}/o.png"],
    ["interpolate", "--from", "walk", "--to", "run", "--steps", "1", "--out", "{tmp}/o.png"],
    ["interpolate", "--from", "walk", "--to", "run", "--seed", "-2", "--out", "{tmp}/o.png"],
    ["interpolate", "--from", "walk", "--to", "fly", "--out", "{tmp}/o.png"],
    ["interpolate", "--from", "walk", "--to", "run", "--out", "{tmp}/o.png", "--motions", "{tmp}/m", "--format", "fbz"],
    ["preview", "{tmp}/missing.bvh", "--out", "{tmp}/o.png"],
    ["preview", "{tmp}/a-file", "--out", "{tmp}/o.png"],
    ["preview", "{tmp}/empty.bvh", "--out", "{tmp}/o.png"],
    ["preview", "{tmp}/empty.bvh", "--out", "{tmp}/o.png", "--every", "0"],
    ["convert", "{tmp}/missing.glb", "{tmp}/o.bvh"],
    ["convert", "{tmp}/empty.bvh", "{tmp}/o.fbx"],
    ["convert", "{tmp}/dir.glb", "{tmp}/o.bvh"],
    ["data", "stats", "{tmp}/no-such-data"],
    ["data", "stats", "{tmp}/empty-folder"],
    ["eval", "--models", "{tmp}/empty-folder", "--report", "{tmp}/r"],
    ["export", "{tmp}/empty-folder"],
    ["train", "--data", "{tmp}/empty-folder", "--out", "{tmp}/run", "--iterations", "1"],
]


@pytest.mark.parametrize("i", range(len(BAD_FLAGS)))
def test_bad_command_lines(i, tmp_path, capsys):
    (tmp_path / "a-file").write_text("x")
    (tmp_path / "empty.bvh").write_text("")
    (tmp_path / "empty-folder").mkdir()
    (tmp_path / "dir.glb").mkdir()
    (tmp_path / "dir-glb").mkdir()
    (tmp_path / "dir-glb" / "walk.glb").mkdir()  # a folder where an output file goes
    argv = [a.format(tmp=tmp_path) for a in BAD_FLAGS[i]]
    if argv[0] == "generate" and "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    before = set(os.listdir(tmp_path))
    code, err = run_case(argv, capsys, [])
    assert code == 2, (argv, err)
    made = set(os.listdir(tmp_path)) - before
    for name in made:  # folders the command made may stay, but empty
        path = tmp_path / name
        assert path.is_dir() and not os.listdir(path), (argv, name, os.listdir(path) if path.is_dir() else None)
    assert not os.listdir(tmp_path / "dir-glb" / "walk.glb") and sorted(os.listdir(tmp_path / "dir-glb")) == ["walk.glb"]


def test_sigkill_during_generate_leaves_nothing_a_reader_mistakes_for_output(tmp_path):
    """20 generate runs killed at seeded random moments: every visible file is a complete
    output our readers take, a temporary file is hidden (a dot-name ending in .partial), and
    a manifest, where one was written, matches the files."""
    import signal
    import subprocess
    import sys
    import time

    from posegen.formats import file_to_sha256

    out = tmp_path / "out"
    rng = np.random.default_rng(7)
    cmd = [sys.executable, "-m", "posegen.cli", "generate", "--action", "walk", "--count", "6", "--frames", "120",
           "--format", "npz,bvh,glb", "--out", str(out)]
    finished = 0
    for _ in range(20):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(float(rng.uniform(0.3, 3.0)))
        proc.send_signal(signal.SIGKILL)
        finished += proc.wait() == 0
        for name in os.listdir(out) if out.exists() else []:
            path = out / name
            if name.startswith("."):
                assert name.endswith((".partial", ".posegen-lock")), name
            elif name.endswith((".npz", ".bvh", ".glb")):
                read_motions(str(path))
        manifest = out / "walk.manifest.json"
        if manifest.exists():
            for rel, digest in json.loads(manifest.read_text())["files"].items():
                assert file_to_sha256(str(out / rel)) == digest, rel
    assert finished < 20, "no run was killed before it finished"


def test_the_folder_writer_is_safe_under_concurrency(tmp_path):
    """Eight threads replace one pose-guide-style folder 40 times each: no error, no leftover
    temporary folder, and the folder holds one writer's complete contents."""
    from concurrent.futures import ThreadPoolExecutor

    from posegen_core._io import atomic_folder

    target = tmp_path / "guides"

    def write(k: int) -> None:
        for i in range(40):
            with atomic_folder(target) as tmp:
                for f in range(5):
                    with open(os.path.join(tmp, f"frame_{f}.txt"), "w") as out:
                        out.write(f"{k}-{i}")

    with ThreadPoolExecutor(8) as pool:
        list(pool.map(write, range(8)))
    assert sorted(os.listdir(tmp_path)) == ["guides"]
    contents = {open(target / f"frame_{f}.txt").read() for f in range(5)}
    assert len(contents) == 1 and sorted(os.listdir(target)) == [f"frame_{f}.txt" for f in range(5)]


@pytest.mark.parametrize("where", ["offset", "frame"])
def test_bvh_values_beyond_any_capture_are_refused_at_their_line(tmp_path, capsys, where):
    """A BVH whose left hip sits 1e300 units out (or a frame holding 1e12) would overflow bone
    lengths and a glb's 32-bit floats: refused naming the file and line, nothing written."""
    motion = Generator.load().generate("walk", n=1, frames=4, seed=0)[0]
    src = tmp_path / "big.bvh"
    write_bvh(motion, str(src))
    lines = src.read_text().splitlines()
    if where == "offset":
        at = next(i for i, ln in enumerate(lines) if ln.strip() == "JOINT left_hip") + 2
        lines[at] = lines[at].split("OFFSET")[0] + "OFFSET 1e300 0 0"
    else:
        at = len(lines) - 2
        values = lines[at].split()
        lines[at] = " ".join(["1e12"] + values[1:])
    src.write_text("\n".join(lines) + "\n")
    code, err = run_case(["convert", src, tmp_path / "x.glb"], capsys, [str(tmp_path / "x.glb")])
    assert code == 2 and f"big.bvh:{at + 1}:" in err and "beyond the 1e+09" in err, err


def test_motions_that_do_not_survive_float32_are_refused_for_glb(tmp_path, capsys):
    """A motion 1e35 m out is fine in float64 (.npz) but its skin matrices would overflow a
    glb's 32-bit floats: refused with a message, nothing written."""
    motion = Generator.load().generate("walk", n=1, frames=4, seed=0)[0]
    far = Motion.from_rotations(motion.root_translation + 1e35, motion.local_quat_wxyz, motion.rest_offsets, motion.fps)
    src = tmp_path / "far.npz"
    far.save_npz(str(src))
    code, err = run_case(["convert", src, tmp_path / "x.glb"], capsys, [str(tmp_path / "x.glb")])
    assert code == 2 and "32-bit" in err, err


def test_a_second_run_into_the_same_output_set_is_refused(tmp_path, capsys):
    """While another live process holds the claim on walk_* in a folder, generate refuses to
    write that set there (and writes nothing); a claim left by a dead process is taken over."""
    import subprocess
    import sys

    out = tmp_path / "out"
    out.mkdir()
    owner = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / ".walk.posegen-lock").write_text(str(owner.pid))
        code, err = run_case(["generate", "--action", "walk", "--frames", "8", "--out", out], capsys, [])
        assert code == 2 and "another PoseGen run is writing 'walk'" in err
        assert sorted(os.listdir(out)) == [".walk.posegen-lock"]  # nothing written beside the other run's claim
    finally:
        owner.kill()
        owner.wait()
    assert main(["generate", "--action", "walk", "--frames", "8", "--out", str(out)]) == 0  # the dead owner's claim
    assert (out / "walk.manifest.json").exists() and not (out / ".walk.posegen-lock").exists()
